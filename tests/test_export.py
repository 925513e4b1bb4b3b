"""replay --export: every entity of every kind of recording the testbed writes, to Parquet."""

import numpy as np
import pyarrow.parquet as pq
import pytest

from sim.recording import read_recording
from testbed import estimate, identify, learn, localize, sweep


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    out = tmp_path_factory.mktemp("kinds")
    spec = out / "s.toml"
    spec.write_text('experiment = "learn"\nseeds = 2\n[base]\nenv = "FrozenLake-v1"\nepisodes = 5\n'
                    'eval_episodes = 2\n[grid]\nalpha = [0.1, 0.5]\n')
    return {
        "learn": learn.run(learn.LearnConfig(env_kwargs={"layout": "grid3x3"}, episodes=4, eval_episodes=2),
                           out=out, stem="learn")[0].recording,
        "estimate": estimate.run(estimate.EstimateConfig(scenarios=["gaussian"], filters=["kf", "pf"], particles=[50],
                                                         seeds=2, steps=12, cloud_every=4), out=out, stem="est")[1],
        "localize": localize.run(localize.LocalizeConfig(layout="grid3x3", seeds=1, steps=4, particles="60"),
                                 out=out, stem="loc")[2],
        "identify": identify.run(identify.IdentifyConfig(steps=20, samples=30, burn_in=5), out=out, stem="id")[2],
        "sweep": sweep.sweep(sweep.load_spec(spec), out / "sw", backend="serial", record="summary")["summary"],
    }


@pytest.mark.parametrize("kind", ["learn", "estimate", "localize", "identify", "sweep"])
def test_every_entity_of_every_kind_exports(recordings, kind, tmp_path):
    rec = read_recording(recordings[kind])
    written = rec.export(tmp_path / kind)
    temporal = [e for e in rec.entities if rec.table(e) is not None]
    assert len(written) == len(temporal) > 0
    for entity in temporal:
        path = tmp_path / kind / (entity.strip("/").replace("/", "__") + ".parquet")
        t = pq.read_table(path)
        assert t.num_rows == rec.table(entity).num_rows, entity
    if kind == "localize":  # the weights, a tensor: its values and shape, row by row
        t = pq.read_table(tmp_path / kind / "localize__0__mcl__weights.parquet").to_pydict()
        for step, shape, values in zip(t["step"], t["shape"], t["values"]):
            w = rec.tensor("/localize/0/mcl/weights", at=step)
            assert shape == list(w.shape) and np.array_equal(values, w.astype(np.float64))


def test_export_into_a_file_is_refused_and_writes_nothing(recordings, tmp_path):
    rec = read_recording(recordings["learn"])
    target = tmp_path / "afile"
    target.write_text("mine")
    with pytest.raises(ValueError, match="a file, not a folder"):
        rec.export(target)
    assert target.read_text() == "mine"
