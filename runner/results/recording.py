"""rerun ``.rrd`` recordings of runs, with their blueprint.

Entity tree of one run under a prefix P (empty for ``tt3000 run``, ``runs/<run id>`` in
``reproduce.rrd``); every signal at the control rate, one entity per plot with its series as the
instances of one ``Scalars`` column (so they share one time column)::

    P/position/<joint>        deg: [desired, actual]
    P/error/<joint>           deg, q_ref - q
    P/torque                  N m: [t1, t2], commanded
    P/payload/mass            kg
    P/telemetry/<name>        controller telemetry: a number, or an array's entries as instances;
                              keys ``group/member`` (Slotine-Li's ``a_hat/b1`` ...) as the instances of P/telemetry/group
    P/arm/link1, P/arm/link1/link2, .../payload   animated 3D arm at about 100 Hz (what a viewer needs)

``compact`` (reproduce.rrd, many runs in one file): P/position holds [t1, t2] actual, the desired ones
are logged once per scenario (/reference/<variant>: [t1, t2]), and P/error holds [t1, t2].

Samples inside a run of equal values are left out (the first and last of each run are kept): a
line plot of what is kept is the same as of every sample, and piecewise-constant signals (the
payload, the supervisor's switch) then take almost no space.

Everything is buffered in numpy during the run and sent with ``send_columns`` at the end (one
call per entity), which costs far less than logging row by row.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from tt3000.models import JOINTS
from tt3000.runner.config.files import atomic_write_bytes
from tt3000.runner.results.blueprints import run_blueprint
from tt3000.runner.sim.result import SimResult

TIMELINE = "sim_time"
DESIRED_COLOR = (120, 120, 120)
JOINT_COLORS = {"t1": (31, 119, 180), "t2": (214, 39, 40)}
#: Rate of the arm's pose in a recording (Hz): smooth to the eye, a tenth of the 1 kHz control rate.
POSE_RATE_HZ = 100.0


def recording_id(config: Mapping[str, Any]) -> str:
    """A deterministic recording id from the run's configuration."""
    digest = hashlib.sha256(json.dumps(config, sort_keys=True, default=str).encode()).hexdigest()
    return digest[:32]


def kept_rows(values: np.ndarray) -> np.ndarray:
    """Rows of (N, k) values to store: all but those inside a run of rows equal to both neighbours."""
    v = np.asarray(values).reshape(values.shape[0], -1)
    n = v.shape[0]
    if n <= 2:
        return np.arange(n)
    same_prev = np.all(v[1:-1] == v[:-2], axis=1)
    same_next = np.all(v[1:-1] == v[2:], axis=1)
    inner = np.flatnonzero(~(same_prev & same_next)) + 1
    return np.concatenate([[0], inner, [n - 1]])


#: Distinct colours for the series of one telemetry panel (a qualitative palette, readable on dark).
PALETTE = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
           (227, 119, 194), (188, 189, 34), (23, 190, 207), (250, 250, 250)]


def palette(k: int) -> list[tuple[int, int, int]]:
    """k distinct colours: the palette, then evenly spaced hues (golden-ratio steps) beyond it."""
    import colorsys

    out = PALETTE[:k]
    for i in range(k - len(out)):
        r, g, b = colorsys.hsv_to_rgb((0.13 + 0.618034 * i) % 1.0, 0.65, 0.95)
        out.append((int(r * 255), int(g * 255), int(b * 255)))
    return out


def _series(rec: rr.RecordingStream, path: str, t: np.ndarray, values: np.ndarray, names: Sequence[str],
            colors: Sequence[Sequence[int]], widths: Sequence[float] | None = None, step: bool = False) -> None:
    """Scalars (N, k) of one entity, with the style of its k series (static); constant runs thinned.

    ``step``: a piecewise-constant signal (the payload mass), drawn as steps (held until the next
    value) and never averaged over a pixel (rerun's default aggregation would draw a switch as a ramp)."""
    values = np.asarray(values, dtype=float).reshape(t.size, -1)
    rows = kept_rows(values)
    style = {"interpolation_mode": "StepAfter", "aggregation_policy": "Off"} if step else {}
    rec.log(path, rr.SeriesLines(colors=list(colors), names=list(names),
                                 widths=list(widths) if widths is not None else [1.5] * len(names), **style),
            static=True)
    rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=t[rows])],
                     columns=rr.Scalars.columns(scalars=values[rows]))


def log_reference(rec: rr.RecordingStream, t: np.ndarray, qref: np.ndarray, path: str) -> str:
    """The desired positions (deg) [t1, t2] at ``path``, once: shared by every run of one scenario."""
    _series(rec, path, t, np.degrees(qref), [f"{j} desired" for j in JOINTS], [DESIRED_COLOR, DESIRED_COLOR], [1.0, 1.0])
    return path


def telemetry_groups(telemetry: Mapping[str, np.ndarray]) -> dict[str, tuple[list[str], np.ndarray]]:
    """Telemetry as entities: name -> (series names, (N, k) values); keys ``group/member`` of scalars are
    the members of one entity ``group``."""
    out: dict[str, tuple[list[str], list[np.ndarray]]] = {}
    for name, arr in telemetry.items():
        a = np.asarray(arr, dtype=float)
        a = a.reshape(a.shape[0], -1)
        group, sep, member = name.partition("/")
        if sep and a.shape[1] == 1:
            names, cols = out.setdefault(group, ([], []))
            names.append(name)
            cols.append(a)
        else:
            out[name] = ([name] if a.shape[1] == 1 else [f"{name}/{i}" for i in range(a.shape[1])], [a])
    return {k: (names, np.hstack(cols)) for k, (names, cols) in out.items()}


def log_run(
    rec: rr.RecordingStream,
    result: SimResult,
    geometry: Mapping[str, float],
    prefix: str = "",
    label: str = "",
    compact: bool = False,
) -> list[str]:
    """Log one run's time series and the animated arm under ``prefix``; return the entity paths.

    ``compact``: the layout for many runs in one file (module docstring); the desired positions are
    then logged once elsewhere (:func:`log_reference`).
    """
    p = prefix.rstrip("/")
    base = f"{p}/" if p else ""
    t = result.t
    tag = f"{label} " if label else ""
    colors = [JOINT_COLORS[j] for j in JOINTS]
    paths: list[str] = []
    if compact:
        _series(rec, f"{base}position", t, np.degrees(result.q), [f"{tag}{j} actual" for j in JOINTS], colors)
        _series(rec, f"{base}error", t, np.degrees(result.qref - result.q), [f"{tag}{j} error (deg)" for j in JOINTS], colors)
        paths += [f"{base}position", f"{base}error"]
    else:
        for i, j in enumerate(JOINTS):
            pos, err = f"{base}position/{j}", f"{base}error/{j}"
            _series(rec, pos, t, np.degrees(np.column_stack([result.qref[:, i], result.q[:, i]])),
                    [f"{tag}{j} desired", f"{tag}{j} actual"], [DESIRED_COLOR, JOINT_COLORS[j]], [1.0, 1.5])
            _series(rec, err, t, np.degrees(result.qref[:, i] - result.q[:, i]), [f"{tag}{j} error (deg)"],
                    [JOINT_COLORS[j]])
            paths += [pos, err]
    _series(rec, f"{base}torque", t, result.tau, [f"{tag}{j} torque (N m)" for j in JOINTS], colors)
    _series(rec, f"{base}payload/mass", t, result.payload_mass, [f"{tag}payload (kg)"], [(230, 120, 20)], step=True)
    paths += [f"{base}torque", f"{base}payload/mass"]
    for name, (names, a) in telemetry_groups(result.telemetry).items():
        k = a.shape[1]
        _series(rec, f"{base}telemetry/{name}", t, a, [f"{tag}{n}" for n in names], colors if k == 2 else palette(k))
        paths.append(f"{base}telemetry/{name}")
    return paths + _log_arm(rec, result, geometry, base)


def pose_rows(t: np.ndarray, rate_hz: float = POSE_RATE_HZ) -> np.ndarray:
    """Rows at which the arm's pose is logged: one every 1/rate s (every row if the run is slower), and the last."""
    if t.size < 2:
        return np.arange(t.size)
    step = max(1, int(round(1.0 / (rate_hz * float(t[1] - t[0])))))
    rows = np.arange(0, t.size, step)
    return rows if rows[-1] == t.size - 1 else np.append(rows, t.size - 1)


def _log_arm(rec: rr.RecordingStream, result: SimResult, geometry: Mapping[str, float], base: str) -> list[str]:
    l1, l2, r = geometry["l1"], geometry["l2"], geometry["payload_radius"]
    link1, link2, load = f"{base}arm/link1", f"{base}arm/link1/link2", f"{base}arm/link1/link2/payload"
    rec.log(f"{base}arm/base", rr.Capsules3D(lengths=[0.45], radii=[0.09], translations=[[0, 0, 0]],
                                             colors=[(80, 80, 90)]), static=True)
    rec.log(f"{link1}/shape", rr.Capsules3D(lengths=[l1], radii=[0.05], translations=[[0, 0, 0]],
                                            quaternions=[rr.Quaternion(xyzw=[0, 0.70710678, 0, 0.70710678])],
                                            colors=[(220, 220, 230)]), static=True)
    rec.log(f"{link2}/shape", rr.Capsules3D(lengths=[l2], radii=[0.04], translations=[[0, 0, 0.06]],
                                            quaternions=[rr.Quaternion(xyzw=[0, 0.70710678, 0, 0.70710678])],
                                            colors=[(200, 200, 215)]), static=True)
    rec.log(f"{load}/shape", rr.Ellipsoids3D(half_sizes=[[r, r, r]], colors=[(220, 110, 25)],
                                             fill_mode="solid"), static=True)
    # Where each link sits never changes (static); how it turns does (at the pose rate).
    rec.log(link1, rr.Transform3D(translation=[0.0, 0.0, 0.45]), static=True)
    rec.log(link2, rr.Transform3D(translation=[l1, 0.0, 0.0]), static=True)
    rec.log(load, rr.Transform3D(translation=[l2, 0.0, -0.16]), static=True)
    t = result.t
    rows = pose_rows(t)
    idx = [rr.TimeColumn(TIMELINE, duration=t[rows])]
    rec.send_columns(link1, indexes=idx, columns=rr.Transform3D.columns(quaternion=_z_rotation(result.q[rows, 0])))
    rec.send_columns(link2, indexes=idx, columns=rr.Transform3D.columns(quaternion=_z_rotation(result.q[rows, 1])))
    # The load: shown at the flange while carried, shrunk to nothing while not; logged when that changes.
    carried = result.payload_mass > 0.0
    changes = np.flatnonzero(np.concatenate([[True], carried[1:] != carried[:-1]])) if carried.size else np.zeros(0, int)
    scale = np.where(carried[changes], 1.0, 1e-6)
    rec.send_columns(load, indexes=[rr.TimeColumn(TIMELINE, duration=t[changes])],
                     columns=rr.Transform3D.columns(scale=np.column_stack([scale, scale, scale])))
    return [link1, link2, load]


def write_run_recording(
    path: Path,
    result: SimResult,
    geometry: Mapping[str, float],
    config: Mapping[str, Any],
    title: str = "",
) -> None:
    """recording.rrd of one run, with its blueprint; made in memory, then written atomically.

    Not through rerun's file sink: when the file cannot be written (a full disk, a file-size limit)
    its flush waits for ever (rerun-sdk 0.46); here the write is ours and fails with an OSError."""
    rec = rr.RecordingStream("tt3000", recording_id=recording_id(config))
    stream = rec.binary_stream()
    groups = {name: a.shape[1] for name, (_names, a) in telemetry_groups(result.telemetry).items()}
    rec.send_blueprint(run_blueprint(title=title, reach=geometry["l1"] + geometry["l2"], telemetry_series=groups),
                       make_active=False, make_default=True)
    rec.send_recording_name(title or "tt3000 run")
    log_run(rec, result, geometry)
    data = stream.read(flush=True) or b""
    rec.disconnect()
    atomic_write_bytes(path, data)


def _z_rotation(angle: np.ndarray) -> np.ndarray:
    """Quaternions (x, y, z, w), (N, 4), of rotations by angle (N,) rad about z."""
    h = 0.5 * np.asarray(angle, dtype=float)
    z = np.zeros_like(h)
    return np.column_stack([z, z, np.sin(h), np.cos(h)])
