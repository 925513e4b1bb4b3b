"""The viewer layouts the testbed's recordings open with, one per kind of run.

Each layout shows what its user wants first, every view named, on the timeline its plots are
drawn against (the time panel's); each view's query names exactly the entities it shows, and a
text view gets one document (``/meta`` alone, not the ``/meta/json``, ``/meta/status``... under
it). A 3D view appears only for kinds that record a ``/world``. ``tests/test_viewer.py`` opens one
recording of each kind in a headless viewer and checks what it shows.
"""

from __future__ import annotations

import rerun as rr
import rerun.blueprint as rrb

#: Colours of the estimators, the same in every view (truth is white).
_COLOURS = {"truth": (230, 230, 230), "kf": (31, 119, 180), "ekf": (44, 160, 44), "ukf": (255, 127, 14),
            "pf": (214, 39, 40), "apf": (148, 103, 189), "hmm": (23, 190, 207), "mcl": (214, 39, 40),
            "reference": (150, 150, 150)}
#: The estimate kind's filters as they are labelled by default (``estimation.record.filter_label``).
ESTIMATE_FILTERS = ("KF", "EKF", "UKF", "PF-1000", "APF-1000")
CONTROL_ESTIMATORS = ("truth", "kf", "ukf", "pf")
NAVIGATE_POLICIES = ("qmdp", "mls", "voting", "dual", "pbvi", "oracle")


def _colour(name: str) -> tuple[int, int, int]:
    key = name.lower().split("-")[0]
    if key in _COLOURS:
        return _COLOURS[key]
    h = sum(map(ord, key)) * 2654435761 % 2**24
    return (64 + (h >> 16) % 192, 64 + (h >> 8) % 192, 64 + h % 192)


def _run_text(entity: str = "/meta", name: str = "run") -> rrb.TextDocumentView:
    """One text document: the entity itself, not what is logged beneath it."""
    return rrb.TextDocumentView(origin=entity, contents="$origin", name=name)


def _band(name: str, what: str = "") -> rr.SeriesLines:
    """``[x - 2σ, x, x + 2σ]``: the estimate drawn bold between its thin band."""
    c = _colour(name)
    faint = tuple(int(0.55 * v) for v in c)
    label = f"{name} {what}".strip()
    return rr.SeriesLines(colors=[faint, c, faint], widths=[1.0, 2.5, 1.0],
                          names=[f"{label} - 2σ", label, f"{label} + 2σ"])


def _camera(origin: str, name: str) -> rrb.Spatial2DView:
    """The top camera's video (``--record-video``)."""
    return rrb.Spatial2DView(origin=origin, name=name, contents="$origin")


def _learn(video: bool = False) -> list:
    world = rrb.Spatial3DView(origin="/world", name="maze: walls, greedy policy, path", contents="$origin/**")
    if video:
        world = rrb.Vertical(world, _camera("/video", "camera: episodes 0, 1, 8, 27, ... and the first evaluation"))
    return [rrb.Horizontal(
        world,
        rrb.Vertical(
            rrb.TimeSeriesView(origin="/episodes", name="return per episode",
                               contents=["/episodes/return"],
                               overrides={"/episodes/return": rr.SeriesLines(names="return", widths=1.5)}),
            rrb.TimeSeriesView(origin="/episodes", name="length per episode (steps)",
                               contents=["/episodes/length"],
                               overrides={"/episodes/length": rr.SeriesLines(names="length", widths=1.5)}),
            rrb.TensorView(origin="/learning/q", name="Q-table (state x action)", contents="$origin",
                           view_fit="fill"),
            _run_text(),
            row_shares=[2, 2, 2, 1]),
        column_shares=[3, 2]),
        rrb.TimePanel(state="collapsed", timeline="episode")]


def _localize(seed: int, video: bool = False) -> list:
    base = f"/localize/{seed}"
    names = {"mcl": "MCL", "hmm": "HMM", "ukf": "UKF"}
    overrides = {f"{base}/{m}/error": rr.SeriesLines(names=[label], colors=[_colour(m)], widths=1.5)
                 for m, label in names.items()}
    return [rrb.Horizontal(
        rrb.Spatial2DView(origin="/localize", name=f"seed {seed}: map, MCL cloud, rays, truth",
                          contents=["/localize/map/**", f"{base}/view/**"]),
        rrb.Vertical(
            rrb.TimeSeriesView(origin=base, name=f"seed {seed}: distance from the truth (m)",
                               contents=[f"{base}/{m}/error" for m in names], overrides=overrides),
            rrb.Spatial2DView(origin=f"{base}/hmm", name=f"seed {seed}: HMM belief over the cells",
                              contents=[f"{base}/hmm/belief"]),
            *([_camera(f"/video/{seed}", f"seed {seed}: camera, MCL cloud and estimates")] if video else []),
            _run_text("/meta/report/table", "results"),
            row_shares=[2, 2, 2, 2] if video else [2, 2, 2]),
        column_shares=[3, 2]),
        rrb.TimePanel(state="collapsed", timeline="step")]


def _estimate(seed: int, scenario: str, filters) -> list:
    base = f"/estimation/{scenario}/seed{seed}"
    truth = {f"{base}/truth": rr.SeriesLines(names=["truth position", "truth velocity"],
                                            colors=[_COLOURS["truth"]] * 2, widths=2.0, visible_series=[True, False])}
    per_filter = [rrb.TimeSeriesView(origin=f"{base}/{f}", name=f"{f}: position ± 2σ against truth (m)",
                                     contents=[f"{base}/truth", f"{base}/{f}/position"],
                                     overrides=truth | {f"{base}/{f}/position": _band(f)})
                  for f in filters]

    def consistency(what: str, label: str) -> rrb.TimeSeriesView:  # one curve per filter, its own axis
        over = {f"{base}/{f}/{what}": rr.SeriesLines(names=f, colors=[_colour(f)], widths=1.2) for f in filters}
        return rrb.TimeSeriesView(origin=base, name=f"seed {seed}: {label} per step", contents=list(over),
                                  overrides=over)

    return [rrb.Horizontal(
        rrb.Vertical(
            rrb.Spatial3DView(origin="/world", name="cart (first run)", contents="$origin/**"),
            rrb.Grid(*per_filter, grid_columns=2),
            row_shares=[1, 3]),
        rrb.Vertical(
            consistency("nees", "NEES (2 is consistent)"),
            consistency("nis", "NIS (1 is consistent)"),
            _run_text("/meta/report/table", "results: every scenario and filter"),
            row_shares=[1, 1, 2]),
        column_shares=[3, 2]),
        rrb.TimePanel(state="collapsed", timeline="step")]


def _identify() -> list:
    """The chain on the ``sample`` timeline (the run it identified from is on ``step``: not plottable
    on the same time axis, so it is left to ``testbed plot``)."""
    return [rrb.Horizontal(
        rrb.Vertical(
            rrb.TimeSeriesView(origin="/mcmc", name="MCMC chain: damping (N s/m)", contents=["/mcmc/damping"],
                               overrides={"/mcmc/damping": rr.SeriesLines(names="damping", widths=1.0)}),
            rrb.TimeSeriesView(origin="/mcmc", name="MCMC chain: sensor noise σ (m)", contents=["/mcmc/sigma"],
                               overrides={"/mcmc/sigma": rr.SeriesLines(names="sigma", widths=1.0)})),
        _run_text("/meta/report/table", "posterior and the tuned filter"),
        column_shares=[3, 2]),
        rrb.TimePanel(state="collapsed", timeline="sample")]


def _control(seed: int, scenario: str, estimators) -> list:
    base = f"/control/{scenario}/seed{seed}"
    first = estimators[0]
    views = [rrb.TimeSeriesView(origin=base, name=f"{scenario}, seed {seed}: position (m), truth and reference",
                                contents=[f"{base}/{first}/reference"] + [f"{base}/{e}/truth" for e in estimators],
                                overrides={f"{base}/{first}/reference": rr.SeriesLines(
                                    names="reference", colors=[_COLOURS["reference"]], widths=2.5)}
                                | {f"{base}/{e}/truth": rr.SeriesLines(names=f"on {e}", colors=[_colour(e)],
                                                                        widths=1.2) for e in estimators}),
             rrb.TimeSeriesView(origin=base, name=f"{scenario}, seed {seed}: force (N)",
                                contents=[f"{base}/{e}/force" for e in estimators],
                                overrides={f"{base}/{e}/force": rr.SeriesLines(names=f"on {e}", colors=[_colour(e)],
                                                                                widths=1.0) for e in estimators})]
    return [rrb.Horizontal(rrb.Vertical(*views), _run_text("/meta/report/table", "results"), column_shares=[3, 2]),
            rrb.TimePanel(state="collapsed", timeline="step")]


def _navigate(seed: int, policies, video: bool = False) -> list:
    base = f"/navigate/{seed}"
    camera = [_camera(f"/video/{seed}/{policies[0]}", f"seed {seed}: camera, {policies[0]}'s walk and belief")] \
        if video else []
    return [rrb.Horizontal(
        rrb.Grid(*[rrb.Spatial2DView(origin=f"{base}/{p}/belief/map", name=f"seed {seed}: {p}'s belief",
                                     contents="$origin") for p in policies[:4]], grid_columns=2),
        rrb.Vertical(
            rrb.TimeSeriesView(origin=base, name=f"seed {seed}: localisation error (cells)",
                               contents=[f"{base}/{p}/error" for p in policies],
                               overrides={f"{base}/{p}/error": rr.SeriesLines(names=p, colors=[_colour(p)])
                                          for p in policies}),
            *camera,
            _run_text("/meta/report/table", "results"),
            row_shares=[1, 1, 1] if video else [1, 1]),
        column_shares=[3, 2]),
        rrb.TimePanel(state="collapsed", timeline="step")]


def _sweep(groups: int) -> list:
    curves = [f"/sweep/g{i}/return" for i in range(groups)]
    return [rrb.Horizontal(
        rrb.TimeSeriesView(origin="/sweep", name="return per episode: mean ± 95% CI per group", contents=curves),
        rrb.Vertical(*[_run_text(f"/sweep/g{i}/label", f"g{i}") for i in range(min(groups, 4))]),
        column_shares=[3, 1]),
        rrb.TimePanel(state="collapsed", timeline="episode")]


def blueprint(kind: str, *, seed: int = 0, scenario: str | None = None, filters=None, groups: int = 4,
              video: bool = False) -> rrb.Blueprint:
    """The layout a recording of ``kind`` opens with. ``seed``: the recorded seed shown (the first,
    by default 0); ``scenario``: the cart scenario shown (estimate: gaussian, control: gaussian);
    ``filters``: the estimators' labels as recorded (estimate: ``ESTIMATE_FILTERS``, control:
    ``CONTROL_ESTIMATORS``, navigate: ``NAVIGATE_POLICIES``); ``groups``: a sweep's groups shown;
    ``video``: the run logged its camera (``--record-video``; learn, localize, navigate)."""
    if kind == "learn":
        parts = _learn(video)
    elif kind == "localize":
        parts = _localize(seed, video)
    elif kind == "estimate":
        parts = _estimate(seed, scenario or "gaussian", tuple(filters or ESTIMATE_FILTERS))
    elif kind == "identify":
        parts = _identify()
    elif kind == "control":
        parts = _control(seed, scenario or "gaussian", tuple(filters or CONTROL_ESTIMATORS))
    elif kind == "navigate":
        parts = _navigate(seed, tuple(filters or NAVIGATE_POLICIES), video)
    elif kind == "sweep":
        parts = _sweep(groups)
    else:  # what the viewer makes of it, and the run's metadata
        return rrb.Blueprint(auto_layout=True, auto_views=True, collapse_panels=True)
    # the layout's own name, in the viewer's blueprint panel (rerun 0.46 names a blueprint by its root)
    parts[0].name = {"learn": "learn: curves, maze, Q-table", "identify": "identify: chain and posterior",
                     "sweep": "sweep: the groups' returns"}.get(kind, f"{kind}: seed {seed}"
                                                                 + (f", {scenario or 'gaussian'}"
                                                                    if kind in ("estimate", "control") else ""))
    return rrb.Blueprint(*parts, auto_layout=False, auto_views=False, collapse_panels=True)


def of_config(kind: str, cfg) -> rrb.Blueprint:
    """The layout of a run of ``kind`` with config ``cfg``: what it shows first is the run's own
    first seed and first scenario, and its views are named by the filters' labels as recorded."""
    if kind == "estimate":
        from estimation.cart.compare import PARTICLE_FILTERS
        from estimation.cart.scenarios import applicable
        from estimation.record import filter_label
        first = cfg.scenarios[0]
        labels = [filter_label(f.upper(), n) for f in cfg.filters if applicable(f, first)
                  for n in (cfg.particles if f in PARTICLE_FILTERS else [None])]
        return blueprint(kind, seed=cfg.seed, scenario=first, filters=labels)
    if kind == "control":
        return blueprint(kind, seed=cfg.seed, scenario=cfg.scenarios[0],
                         filters=[e.replace(":", "-") for e in cfg.estimators])
    video = bool(getattr(cfg, "record_video", False))
    if kind == "navigate":
        return blueprint(kind, seed=cfg.seed, video=video, filters=[p.replace("/", "_") for p in cfg.policies])
    if kind == "localize":
        return blueprint(kind, seed=cfg.seed, video=video)
    return blueprint(kind, video=video)
