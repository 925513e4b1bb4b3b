"""The viewer layouts the testbed's recordings open with, one per kind of run."""

from __future__ import annotations

import rerun.blueprint as rrb


def blueprint(kind: str, *, seed: int = 0) -> rrb.Blueprint:
    """The world, the time series that matter for ``kind``, and the run's metadata (``seed``: the
    localisation seed shown first)."""
    env = [rrb.TimeSeriesView(origin="/metrics", name="rewards"),
           rrb.TimeSeriesView(origin="/actions", name="actions"),
           rrb.TimeSeriesView(origin="/sensors", name="sensors")]
    series = {
        "learn": [rrb.TimeSeriesView(origin="/episodes", name="episodes"),
                  rrb.TensorView(origin="/learning/q", name="Q-table")] + env,
        "estimate": [rrb.TimeSeriesView(origin="/estimation", name="estimates"),
                     rrb.Spatial2DView(origin="/particles", name="particles (x, v)")],
        "identify": [rrb.TimeSeriesView(origin="/mcmc", name="MCMC chain"),
                     rrb.TimeSeriesView(origin="/estimation", name="run")],
        "localize": [rrb.Spatial2DView(origin="/localize", name=f"seed {seed}: particles, estimates, rays",
                                       contents=["/localize/map/**", f"/localize/{seed}/view/**",
                                                 f"/localize/{seed}/mcl/particles"]),
                     rrb.Spatial2DView(origin=f"/localize/{seed}/hmm", name="HMM belief"),
                     rrb.TimeSeriesView(origin=f"/localize/{seed}", name="poses",
                                        contents=[f"/localize/{seed}/truth", f"/localize/{seed}/*/pose"])],
        "control": [rrb.TimeSeriesView(origin="/control", name="positions: truth, reference, estimate")],
        "navigate": [rrb.Spatial2DView(origin=f"/navigate/{seed}/qmdp/belief/map", name=f"seed {seed}: QMDP's belief"),
                     rrb.TimeSeriesView(origin=f"/navigate/{seed}", name="localisation error",
                                        contents=[f"/navigate/{seed}/*/error"])],
    }.get(kind, env)
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="/world", name="world"),
            rrb.Vertical(rrb.Tabs(*series), rrb.TextDocumentView(origin="/meta", name="run"), row_shares=[3, 1]),
            column_shares=[3, 2]),
        collapse_panels=True)
