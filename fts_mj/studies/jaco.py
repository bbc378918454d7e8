"""Four Kinova Jacos under the paper's law: the study behind the Jaco results page.

    python scripts/jaco_study.py [--frame FRAME.png]      (prints the figures)
    python -m fts_mj.studies.numbers --write --only jaco --out DIR   (writes DIR/jaco.json)

Runs fts_mj/scenarios/jaco.toml (10 s) and variants of it, and prints:
  1. settling times and final errors with plant.compensate = "bias" and "bias+passive";
  2. the residual error that friction loss leaves (the same run on a copy of the arm whose
     friction loss is zeroed, written to a temporary folder: nothing is copied into the repo);
  3. torque peaks per joint (and when), joint-limit hits, the largest constraint force;
  4. the estimator tracking a sine leader (outside the paper's theory);
  5. microseconds per step of the run against raw mj_step of the same compiled scene.
"""
from __future__ import annotations

import os
import tempfile
import time
import warnings

import numpy as np

from fts_mj.api import simulate
from fts_mj.errors import TheoryWarning
from fts_mj.scenario import load_scenario
from fts_mj.atomic import write_text
from fts_mj.model.scene import compile_scene, resolve_arm


def sine(amplitude: float, frequency: float) -> dict:
    """A sine leader around the ramp's start: every joint amplitude [rad] at frequency [Hz]."""
    return {"leader.kind": "sine", "leader.offset": [0.0, 3.3, 2.6, 0.0, 0.5, 0.0],
            "leader.amplitude": [amplitude] * 6, "leader.frequency": [frequency] * 6, "leader.phase": [0.0] * 6}


SINES = ((0.2, 0.1), (0.4, 0.2))  # (amplitude [rad], frequency [Hz]): slow, and 4x the acceleration x 2


def simulate(s):
    """simulate with the TheoryWarnings of a scenario outside the theory silenced."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TheoryWarning)
        return simulate(s)


def residual(r, last: float = 1.0) -> float:
    """max |x_i - x0| over the last ``last`` seconds [rad]."""
    tr = r.trajectory
    k = tr.t >= tr.t[-1] - last
    return float(tr.position_error[k].max())


def frictionless_arm(folder: str) -> str:
    """dm_control's Jaco with frictionloss 0 on every joint, in ``folder`` (its common.xml and
    mesh folder linked, not copied)."""
    src = resolve_arm(load_scenario("jaco").model.arm)
    text = src.read_text().replace('frictionloss="2"', 'frictionloss="0"').replace('frictionloss="1"', 'frictionloss="0"')
    for name in ("common.xml", "meshes_decimated"):
        os.symlink(src.parent / name, os.path.join(folder, name))
    out = os.path.join(folder, "jaco_frictionless.xml")
    write_text(out, text)
    return out


def raw_step_us(scenario, tau: np.ndarray) -> float:
    """[us] per plain mj_step of the compiled scene replaying the run's joint torques ``tau``
    (steps, N, dof) as ctrl, from the run's initial state: the same physics along the same
    trajectory, without the law, the gate or the log."""
    import mujoco

    sc = compile_scene(scenario)
    m = sc.model
    act, gear = sc.actuator_id.ravel(), sc.gear.ravel()
    ctrl = tau.reshape(len(tau), -1) / gear
    best = np.inf
    for _ in range(3):
        d = mujoco.MjData(m)
        d.qpos[sc.qpos_adr] = np.array(scenario.initial.x)
        t0 = time.perf_counter()
        for k in range(len(ctrl)):
            d.ctrl[act] = ctrl[k]
            mujoco.mj_step(m, d)
        best = min(best, (time.perf_counter() - t0) / len(ctrl))
    return best * 1e6


def _summary(r) -> dict:
    m = r.metrics
    return {"settle_x": m["settling_time_position"], "settle_xd": m["settling_time_velocity"],
            "settle_vhat": m["settling_time_estimator"], "final_e": m["final_position_error"],
            "last_1s_e": residual(r), "final_ev": m["final_velocity_error"]}


def compute(*, speed: bool = True) -> dict:
    """Every figure of the study as plain numbers (what the Jaco results page quotes,
    through fts_mj.studies.numbers); ``speed`` False skips the timing."""
    jaco = load_scenario("jaco")
    out = {"scenario": jaco}
    runs = {c: simulate(jaco.replace({"plant.compensate": c})) for c in ("bias", "bias+passive")}
    out["bias"], out["passive"] = _summary(runs["bias"]), _summary(runs["bias+passive"])
    with tempfile.TemporaryDirectory() as tmp:
        out["frictionless"] = _summary(simulate(jaco.replace({"model.arm": frictionless_arm(tmp),
                                                              "plant.compensate": "bias+passive"})))
    base = runs["bias"]
    out["run"] = base
    tr, m = base.trajectory, base.metrics
    out["tau_peak"] = np.abs(tr.tau).max(axis=(0, 1)).tolist()
    out["tau_peak_time"] = float(tr.t[np.abs(tr.tau).max(axis=(1, 2)).argmax()])
    out["tau_peak_after_1s"] = np.abs(tr.tau[tr.t >= 1.0]).max(axis=(0, 1)).tolist()
    out["tau_rms"] = float(np.sqrt(np.mean(tr.tau ** 2)))
    out["limit_hits"] = m["joint_limit_hits"]
    out["constraint_force"] = m["max_constraint_force"]
    sc = compile_scene(jaco)
    out["limits"] = sc.model.jnt_range[sc.layout.joint_id[0]].tolist()
    out["x_span"] = [[float(tr.x[:, :, j].min()), float(tr.x[:, :, j].max())] for j in range(tr.dof)]
    out["sines"] = []
    for amp, freq in SINES:
        st = simulate(jaco.replace(sine(amp, freq))).trajectory
        late = st.t >= 7.0  # communicating without rest from 6.3 s on (the paper's schedule)
        out["sines"].append({"amplitude": amp, "frequency": freq, "speed": float(np.abs(st.xd0).max()),
                             "acceleration": amp * (2 * np.pi * freq) ** 2,
                             "est_late": float(st.estimator_error[late].max()), "est_final": float(st.estimator_error[-1]),
                             "pos_late": float(st.position_error[late].max()), "pos_final": float(st.position_error[-1])})
    if speed:
        best = min((simulate(jaco) for _ in range(2)), key=lambda r: r.metrics["wall_time_s"])
        out["us_run"] = best.metrics["wall_time_s"] / best.metrics["steps"] * 1e6
        out["us_raw"] = raw_step_us(jaco, best.trajectory.tau)
    return out
