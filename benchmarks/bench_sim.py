"""Speed of the MuJoCo twin: real-time factor of the whole scene, and the render rate.

Run: ``MUJOCO_GL=osmesa .venv/bin/python benchmarks/bench_sim.py``

Every number is a ratio measured in this one process, so it holds on a noisy machine:

* real-time factor (simulated s per wall s) of the expert's bimanual pull on the tight garment —
  twin core alone (controllers + physics), and through the backend (physics thread, drain, guide)
  — against MuJoCo stepping the same model with no controller at all;
* the garment's cost: the same scene stepped without cloth contacts against with them;
* offscreen rendering at 640×480: frames/s of render alone and of step + render.
"""

from __future__ import annotations

import time

import mujoco

from dresscapture.robots.base import Gripper
from dresscapture.robots.sim import SimBackend, SimConfig
from dresscapture.sim.expert import DressingExpert, ExpertStyle, run_driver
from dresscapture.sim.render import Renderer
from dresscapture.sim.scene import TIMESTEP, build_scene
from dresscapture.sim.trial import grasp_garment
from dresscapture.sim.twin import Twin


def _grasped_twin(config: SimConfig) -> Twin:
    twin = Twin(build_scene(config.scene_config()))
    points = twin.cloth_points()[list(twin.scene.grasp_points)]
    for arm in range(2):
        twin.set_target(arm, points[arm])
    for _ in range(int(1.5 / TIMESTEP)):
        twin.step()
    for arm in range(2):
        twin.gripper(arm, Gripper.GRASP)
    for _ in range(int(0.3 / TIMESTEP)):
        twin.step()
    return twin


def twin_core_rtf(config: SimConfig) -> tuple[float, float, float]:
    """(core RTF, bare-physics RTF, bare physics without cloth contacts) over the pull."""
    twin = _grasped_twin(config)
    expert = DressingExpert(config.subject.keypoints(), ExpertStyle())
    start_qpos, start_qvel = twin.data.qpos.copy(), twin.data.qvel.copy()
    steps = 0
    wall = time.perf_counter()
    state = twin.step()
    while (targets := expert.step(state)) is not None:
        for arm, target in targets.items():
            twin.set_target(arm, target)
        state = twin.step()
        steps += 1
    core = steps * TIMESTEP / (time.perf_counter() - wall)
    model, data = twin.model, twin.data

    def bare(disable_contacts: bool) -> float:
        data.qpos[:], data.qvel[:] = start_qpos, start_qvel
        flags = model.opt.disableflags
        if disable_contacts:
            model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
        t0 = time.perf_counter()
        for _ in range(steps):
            mujoco.mj_step(model, data)
        model.opt.disableflags = flags
        return steps * TIMESTEP / (time.perf_counter() - t0)

    return core, bare(False), bare(True)


def backend_rtf(config: SimConfig) -> float:
    """RTF of the same pull through SimBackend (free-running) and the guiding loop."""
    with SimBackend(config) as robot:
        grasp_garment(robot, (0, 1))
        expert = DressingExpert(robot.subject_keypoints(), ExpertStyle())
        start_sim, wall = robot.read_state().time, time.perf_counter()
        run_driver(robot, expert)
        return (robot.read_state().time - start_sim) / (time.perf_counter() - wall)


def render_rates(config: SimConfig, frames: int = 30) -> tuple[float, float]:
    """(render-only fps, step-to-next-frame + render fps at 30 simulated frames per second)."""
    twin = _grasped_twin(config)
    with Renderer(twin.model, width=640, height=480) as renderer:
        renderer.render(twin.snapshot())  # warm up the GL context
        t0 = time.perf_counter()
        for _ in range(frames):
            renderer.render(twin.snapshot())
        render_only = frames / (time.perf_counter() - t0)
        per_frame = round(1 / 30 / TIMESTEP)
        t0 = time.perf_counter()
        for _ in range(frames):
            for _ in range(per_frame):
                twin.step()
            renderer.render(twin.snapshot())
        with_steps = frames / (time.perf_counter() - t0)
    return render_only, with_steps


def main() -> None:
    for garment in ("tight", "loose"):
        config = SimConfig.posture(131.87, garment, realtime=False)
        core, bare, no_contacts = twin_core_rtf(config)
        backend = backend_rtf(config)
        print(f"{garment} garment, bimanual pull at psi 131.87 deg:")
        print(f"  real-time factor, twin core (controllers + physics): {core:5.2f}")
        print(f"  real-time factor, through SimBackend (thread, drain, guide): {backend:5.2f}")
        print(f"  real-time factor, bare mj_step of the same model: {bare:5.2f}")
        ratios = f"core / bare physics {core / bare:4.2f}, backend / core {backend / core:4.2f}"
        print(f"  ratios: {ratios}")
        print(f"  cloth contacts cost: bare physics {bare:5.2f} vs {no_contacts:5.2f} without them")
    render_only, with_steps = render_rates(SimConfig.posture(131.87, "tight", realtime=False))
    print("offscreen rendering 640x480:")
    print(f"  render only: {render_only:5.1f} frames/s; with the 1/30 s of physics per frame: "
          f"{with_steps:5.1f} frames/s; ratio {with_steps / render_only:4.2f}")  # fmt: skip
    print(f"  sim time per wall time while rendering 30 sim-frames/s: {with_steps / 30:4.2f}")


if __name__ == "__main__":
    main()
