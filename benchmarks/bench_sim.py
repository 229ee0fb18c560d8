"""Speed of the MuJoCo twin: real-time factor of the whole scene, and the render rate.

Run: ``MUJOCO_GL=osmesa .venv/bin/python benchmarks/bench_sim.py``

Every number is a ratio measured in this one process, so it holds on a noisy machine:

* real-time factor (simulated s per wall s) of the expert's bimanual pull on each garment —
  twin core alone (controllers + physics), and through the backend (physics thread, drain, guide)
  — against the time spent in MuJoCo's step functions within the same loop;
* what the cloth's contacts cost: the same loop with contacts disabled;
* offscreen rendering at 640×480: frames/s of render alone and of step + render.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import mujoco

from dresscapture.robots.base import Gripper
from dresscapture.sim.backend import SimBackend, SimConfig
from dresscapture.sim.expert import DressingExpert, ExpertStyle, run_driver
from dresscapture.sim.render import Renderer
from dresscapture.sim.scene import TIMESTEP, build_scene
from dresscapture.sim.trial import grasp_garment
from dresscapture.sim.twin import Twin


def grasped_twin(config: SimConfig, arms: tuple[int, ...] = (0, 1)) -> Twin:
    """A twin core whose ``arms`` went to their grasp points and grasped the garment."""
    twin = Twin(build_scene(config.scene_config()))
    points = twin.cloth_points()[list(twin.scene.grasp_points)]
    for arm in arms:
        twin.set_target(arm, points[arm])
    for _ in range(int(1.5 / TIMESTEP)):
        twin.step()
    for arm in arms:
        twin.gripper(arm, Gripper.GRASP)
    for _ in range(int(0.3 / TIMESTEP)):
        twin.step()
    return twin


class _Timed:
    """Wraps a function and adds up the wall time spent in it."""

    def __init__(self, fn: Callable[..., Any]) -> None:
        self.fn, self.total = fn, 0.0

    def __call__(self, *args: object) -> Any:
        t0 = time.perf_counter()
        result = self.fn(*args)
        self.total += time.perf_counter() - t0
        return result


#: Wall-time shares of the twin core's loop, filled by :func:`twin_core_rtf`.
LoopShares = dict[str, float]


def twin_core_rtf(
    config: SimConfig, *, contacts: bool = True, shares: LoopShares | None = None
) -> tuple[float, float]:
    """(RTF of the twin core over the expert's pull, RTF of its MuJoCo calls alone).

    The second number times ``mj_step1``/``mj_step2`` inside the same closed loop: the physics
    without the Python controllers. ``contacts=False`` disables every contact (the cloth then
    passes through the arm): what the garment's contacts cost. ``shares``, when given, receives
    each part's share of the loop's wall time: MuJoCo's step functions, the arms' impedance
    controllers, the rest of the twin's step (the measured state, the fall-off check, the grasp
    hand-over) and the expert.
    """
    twin = grasped_twin(config)
    if not contacts:
        twin.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    expert = DressingExpert(config.subject.keypoints(), ExpertStyle())
    step1, step2 = _Timed(mujoco.mj_step1), _Timed(mujoco.mj_step2)
    controllers = _Timed(twin._impedance_pair.torques)
    twin._impedance_pair.torques = controllers  # type: ignore[method-assign]
    steps_timed, expert_timed = _Timed(twin.step), _Timed(expert.step)
    mujoco.mj_step1, mujoco.mj_step2 = step1, step2  # type: ignore[assignment]
    try:
        steps = 0
        wall = time.perf_counter()
        state = steps_timed()
        while (targets := expert_timed(state)) is not None:
            for arm, target in targets.items():
                twin.set_target(arm, target)
            state = steps_timed()
            steps += 1
        elapsed = time.perf_counter() - wall
    finally:
        mujoco.mj_step1, mujoco.mj_step2 = step1.fn, step2.fn  # type: ignore[assignment]
    physics = step1.total + step2.total
    if shares is not None:
        shares["MuJoCo"] = physics / elapsed
        shares["controllers"] = controllers.total / elapsed
        shares["rest of the twin step"] = (
            steps_timed.total - physics - controllers.total
        ) / elapsed
        shares["expert"] = expert_timed.total / elapsed
    simulated = steps * TIMESTEP
    return simulated / elapsed, simulated / physics


def backend_rtf(config: SimConfig) -> float:
    """RTF of the same pull through SimBackend (free-running) and the guiding loop."""
    with SimBackend(config) as robot:
        grasp_garment(robot, (0, 1))
        expert = DressingExpert(robot.subject_keypoints(), ExpertStyle())
        start_sim, wall = robot.read_state().time, time.perf_counter()
        run_driver(robot, expert)
        return (robot.read_state().time - start_sim) / (time.perf_counter() - wall)


def render_rates(config: SimConfig, frames: int = 30) -> tuple[float, float]:
    """(render-only fps, fps of 1/30 s of physics + one render per frame)."""
    twin = grasped_twin(config)
    per_frame = round(1 / 30 / TIMESTEP)
    with Renderer(twin.model, width=640, height=480) as renderer:
        renderer.render(twin.snapshot())  # warm up the GL context
        render_time = step_time = 0.0
        for _ in range(frames):  # interleaved, so load changes hit both alike
            t0 = time.perf_counter()
            for _ in range(per_frame):
                twin.step()
            t1 = time.perf_counter()
            renderer.render(twin.snapshot())
            t2 = time.perf_counter()
            step_time += t1 - t0
            render_time += t2 - t1
    return frames / render_time, frames / (render_time + step_time)


def main() -> None:
    for garment in ("tight", "loose"):
        config = SimConfig.posture(131.87, garment, realtime=False)
        shares: LoopShares = {}
        core, physics = twin_core_rtf(config, shares=shares)
        backend = backend_rtf(config)
        no_contacts, _ = twin_core_rtf(config, contacts=False)
        print(f"{garment} garment, bimanual pull at psi 131.87 deg (real-time factors):")
        print(f"  twin core (controllers + physics)          {core:5.2f}")
        print(f"  through SimBackend (thread, drain, guide)  {backend:5.2f}")
        print(f"  MuJoCo's share alone (mj_step1 + mj_step2) {physics:5.2f}")
        print(f"  twin core with contacts disabled           {no_contacts:5.2f}")
        print(
            f"  ratios: core / MuJoCo alone {core / physics:4.2f}, backend / core "
            f"{backend / core:4.2f}, with / without contacts {core / no_contacts:4.2f}"
        )
        step = shares["MuJoCo"] + shares["controllers"] + shares["rest of the twin step"]
        print(
            "  shares of the core's wall time: "
            + ", ".join(f"{part} {100 * share:4.1f} %" for part, share in shares.items())
            + f"; the controllers take {100 * shares['controllers'] / step:4.1f} % of the twin's "
            "step"
        )
    render_only, with_steps = render_rates(SimConfig.posture(131.87, "tight", realtime=False))
    print("offscreen rendering 640x480:")
    print(f"  render only: {render_only:5.1f} frames/s; with the 1/30 s of physics per frame: "
          f"{with_steps:5.1f} frames/s; ratio {with_steps / render_only:4.2f}")  # fmt: skip
    print(f"  sim time per wall time while rendering 30 sim-frames/s: {with_steps / 30:4.2f}")


if __name__ == "__main__":
    main()
