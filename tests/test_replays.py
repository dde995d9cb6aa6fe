"""Replays a user would rather watch (issue 24): step signals drawn as steps, telemetry series in
distinct colours with a legend only where it does not cover the data, the arm framed to fill its view."""

from __future__ import annotations

import numpy as np
import pytest

rr = pytest.importorskip("rerun")


def _series_styles(path):
    from rerun.chunk import RrdReader

    out = {}
    for c in RrdReader(str(path)).stream().to_chunks():
        b = c.to_record_batch()
        cols = {n.split(":")[1]: b.column(n).to_pylist()[0] for n in b.schema.names if n.startswith("SeriesLines:")}
        if cols:
            out[str(c.entity_path)] = cols
    return out


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A run whose telemetry has a group of 13 scalars and a payload that switches from 0 to 1 kg."""
    import tt3000

    d = tmp_path_factory.mktemp("replay")
    (d / "many.py").write_text(
        "from tt3000.controllers.pd import PD\n\n\nclass C(PD):\n"
        "    def telemetry(self):\n        return {f'g/{i}': float(i) for i in range(13)}\n")
    r = tt3000.run(f"{d / 'many.py'}:C", "paper", record=True, out=d / "r",
                   overrides={"duration": 0.2, "payload.schedule": [[0.0, 0.0], [0.1, 1.0]]})
    assert r.status == "ok"
    return d / "r" / "recording.rrd", r


def test_the_payload_is_drawn_as_steps(recording):
    path, r = recording
    style = _series_styles(path)["/payload/mass"]
    assert style["interpolation_mode"] == [rr.components.InterpolationMode.StepAfter.value]
    assert style["aggregation_policy"] == [rr.components.AggregationPolicy.Off.value]  # no averaged ramp
    m = r.timeseries["payload_mass"]
    assert m[0] == 0.0 and m[-1] == 1.0 and set(np.unique(m)) == {0.0, 1.0}  # piecewise constant, as drawn


def test_telemetry_series_have_distinct_colours(recording):
    path, _ = recording
    style = _series_styles(path)["/telemetry/g"]
    assert len(style["names"]) == 13 and len(set(style["colors"])) == 13


def test_the_palette_is_distinct_for_any_count():
    from tt3000.runner.results.recording import palette

    for k in (1, 2, 10, 13, 40):
        p = palette(k)
        assert len(p) == k and len(set(p)) == k and all(0 <= c <= 255 for rgb in p for c in rgb)


def test_a_panel_of_many_series_has_no_legend_over_its_data_and_titles_are_short():
    from tt3000.runner.results import blueprints

    bp = blueprints.run_blueprint(title="a very long controller name on a very long scenario name ",
                                  telemetry_series={"g": 13, "V": 1})
    views = bp.root_container.contents
    names = [str(v.name) for v in views]
    assert all(len(n) <= 30 for n in names), names  # a grid cell shows about 30 characters
    tel = {str(v.name): v for v in views if "telemetry" in str(v.name)}
    assert set(tel) == {"telemetry: g", "telemetry: V"}
    legend = {n: v.properties["PlotLegend"].visible.as_arrow_array().to_pylist() for n, v in tel.items()}
    assert legend == {"telemetry: g": [False], "telemetry: V": [True]}


def test_the_arm_view_is_framed_close():
    from tt3000.runner.results import blueprints

    reach = blueprints.DEFAULT_REACH_M
    view = blueprints.arm("", "", reach)
    eye = view.properties["EyeControls3D"]
    pos = np.array(eye.position.as_arrow_array().to_pylist()[0])
    target = np.array(eye.look_target.as_arrow_array().to_pylist()[0])
    assert 1.2 * reach < np.linalg.norm(pos - target) < 2.0 * reach  # the arm's cylinder fills most of the view
