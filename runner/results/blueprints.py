"""rerun blueprints: how the viewer lays out one run, and the reproduction (the study's Figures 4.3 to 4.8).

The entity tree of a run under a prefix P is in tt3000.runner.results.recording; every layout here
is built from the same panels of it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import rerun.blueprint as rrb

from tt3000.models import JOINTS

#: Columns of the study's figures: Slotine-Li (Figs. 4.3-4.5) beside IAFC (Figs. 4.6-4.8).
SIDE_BY_SIDE = ("slotine_li", "iafc")
TITLES = {"slotine_li": "Slotine-Li", "iafc": "IAFC"}


def _base(prefix: str) -> str:
    p = prefix.strip("/")
    return f"/{p}/" if p else "/"


def position(prefix: str, joint: str, title: str = "") -> Any:
    """Desired and actual position of one joint."""
    return rrb.TimeSeriesView(origin=f"{_base(prefix)}position/{joint}", name=f"{title}{joint.upper()} position (deg)")


def error(prefix: str, joint: str | None = None, title: str = "") -> Any:
    where = f"error/{joint}" if joint else "error"
    what = f"{joint.upper()} tracking error" if joint else "tracking error"
    return rrb.TimeSeriesView(origin=f"{_base(prefix)}{where}", name=f"{title}{what} (deg)")


def torque(prefix: str, title: str = "") -> Any:
    return rrb.TimeSeriesView(origin=f"{_base(prefix)}torque", name=f"{title}control torques (N m)")


def payload(prefix: str, title: str = "") -> Any:
    return rrb.TimeSeriesView(origin=f"{_base(prefix)}payload", name=f"{title}payload mass (kg)")


def telemetry(prefix: str, title: str = "", contents: Sequence[str] | None = None, what: str = "controller telemetry",
              legend: bool = True) -> Any:
    """Telemetry entities (all, or ``contents``); ``legend`` False for a panel of many series (their
    names show on hover), whose legend would cover the data."""
    kw: dict[str, Any] = {"contents": [f"+ $origin/{c}" for c in contents]} if contents else {}
    kw["plot_legend"] = rrb.PlotLegend(corner="LeftTop", visible=legend)
    return rrb.TimeSeriesView(origin=f"{_base(prefix)}telemetry", name=f"{title}{what}", **kw)


#: Most series a telemetry panel shows with a legend.
LEGEND_SERIES = 4


#: Reach of the TT-3000's T1-T2 arm (link1 0.35 m + link2 0.30 m), for views made without its geometry.
DEFAULT_REACH_M = 0.65


def arm(prefix: str, title: str = "", reach: float = DEFAULT_REACH_M) -> Any:
    """The 3D view of the arm, with a camera that frames the whole arm at every pose.

    The arm stands at the origin with z up (base 0.45 m tall, the links of total length ``reach`` m
    turning in the horizontal plane at 0.45-0.51 m), so it stays inside a cylinder of radius ``reach``
    from z = 0 to 0.6 m.  The eye looks at the middle of that cylinder from a three-quarter view above
    it, 3 reaches away (rerun's default camera fits the first frame's bounding box and clips the arm).
    """
    target = (0.0, 0.0, 0.3)
    d = 1.7 * reach  # along the direction (0.6, -0.6, 0.53): the arm's cylinder fills the view
    eye = (target[0] + 0.6 * d, target[1] - 0.6 * d, target[2] + 0.53 * d)
    return rrb.Spatial3DView(origin=f"{_base(prefix)}arm", name=f"{title}arm and payload", line_grid=False,
                             eye_controls=rrb.EyeControls3D(position=eye, look_target=target, eye_up=(0.0, 0.0, 1.0)))


def run_blueprint(prefix: str = "", title: str = "", reach: float = DEFAULT_REACH_M,
                  telemetry_series: dict[str, int] | None = None) -> rrb.Blueprint:
    """One run: per joint position (desired and actual), error, torque, payload, telemetry, the 3D arm.

    Panel names are short (the run's name is the recording's): a grid cell cuts long titles.
    ``telemetry_series``: series per telemetry entity; one panel each, with a legend only where it
    has few series (None: one panel for all)."""
    views = [position(prefix, j) for j in JOINTS]
    views += [error(prefix, None), torque(prefix), payload(prefix)]
    if telemetry_series:
        views += [telemetry(prefix, "", [name], f"telemetry: {name}", legend=k <= LEGEND_SERIES)
                  for name, k in telemetry_series.items()]
    else:
        views.append(telemetry(prefix))
    views.append(arm(prefix, "", reach))
    return rrb.Blueprint(rrb.Grid(*views), collapse_panels=True)


def figure_column(prefix: str, title: str, reference: str) -> Any:
    """The study's figures for one run of a compact recording: positions (desired and actual), errors, torques."""
    b = _base(prefix)
    return rrb.Vertical(
        rrb.TimeSeriesView(origin="/", contents=[f"+ {b}position", f"+ /{reference.strip('/')}"],
                           name=f"{title}: T1, T2 position, desired vs actual (deg)"),
        rrb.TimeSeriesView(origin=f"{b}error", name=f"{title}: T1, T2 tracking error (deg)"),
        torque(prefix, f"{title}: "), name=title)


def reproduce_blueprint(run_ids: Sequence[str], keys: Sequence[str], variants: Sequence[str],
                        reach: float = DEFAULT_REACH_M) -> rrb.Blueprint:
    """Figures 4.3-4.8 side by side (Slotine-Li | IAFC on paper), then the panels of every variant.

    run_ids: every run (``<key>__<variant>``); keys: the run labels in report order; variants: in order.
    The recording is compact (tt3000.runner.results.recording): the desired positions of each variant
    are the shared entity ``/reference/<variant>``.
    """
    have = set(run_ids)

    def col(key: str, variant: str) -> Any:
        return figure_column(f"runs/{key}__{variant}", TITLES.get(key, key), f"reference/{variant}")

    figures = rrb.Horizontal(*(col(k, variants[0]) for k in SIDE_BY_SIDE), name=f"Figures 4.3-4.8 ({variants[0]})")
    iafc, sl = f"runs/iafc__{variants[0]}", f"runs/slotine_li__{variants[0]}"
    extras = rrb.Grid(
        payload(iafc),
        telemetry(iafc, "IAFC: ", ["V_e", "supervisor"], "V_e and supervisor (0/1)"),
        telemetry(iafc, "IAFC: ", ["phi_f_norm", "phi_g_norm"], "parameter norms |phi_f|, |phi_g|"),
        telemetry(sl, "Slotine-Li: ", None, "a_hat, s, V"),
        arm(iafc, "IAFC: ", reach),
        arm(sl, "Slotine-Li: ", reach),
        name="payload, Lyapunov, parameters, 3D",
    )
    tabs = [figures, extras]
    tabs.append(rrb.Grid(*(error(f"runs/{k}__{variants[0]}", None, f"{k}: ") for k in keys
                           if f"{k}__{variants[0]}" in have), name=f"all controllers: error on {variants[0]}"))
    for variant in variants[1:]:
        tabs.append(rrb.Horizontal(*(col(k, variant) for k in SIDE_BY_SIDE), name=f"variant: {variant}"))
    return rrb.Blueprint(rrb.Tabs(*tabs), collapse_panels=True)
