"""Scripted pick-and-place phase (thesis Sec. 3.1.5, Fig. 13) and video rendering.

* :func:`pick_and_place_trajectory` -- UR5e-1 carries each hardware from its storage pose to
  its final pose on the window frame with the PTP + LIN sequence of Fig. 13 (PTP above the
  part, LIN down, grip, LIN up, PTP above the target, LIN down, release, LIN up), as joint and
  mocap trajectories. No learning is involved: every pose is known (Sec. 3.3.2).
* :func:`rollout_trajectory` -- a policy (or random actions) run in the screw-and-handle env;
  ``--run RUN_DIR`` takes a ``train.py`` run's trained policy (`mjxassembly.runs`).
* :class:`SceneRenderer`, :func:`write_video` -- ``mujoco.Renderer`` frames to an MP4/GIF.

Command line::

    python -m mjxassembly.render pickplace --out pickplace.mp4
    python -m mjxassembly.render rollout --out rollout.mp4 --steps 200      # random actions
    python -m mjxassembly.render rollout --run runs/task2-20261214-1200 --hardware ramp --out ramp.mp4

Rendering needs OpenGL: ``MUJOCO_GL=egl`` on a GPU machine, ``MUJOCO_GL=osmesa`` on a CPU
(Debian/Ubuntu package ``libosmesa6``). The variable must be set before MuJoCo is imported;
this module picks ``egl`` when an NVIDIA device is present and ``osmesa`` otherwise if the
variable is unset and MuJoCo is not imported yet.
"""

from __future__ import annotations

import os
import sys

if "MUJOCO_GL" not in os.environ and "mujoco" not in sys.modules:
    os.environ["MUJOCO_GL"] = "egl" if os.path.exists("/dev/nvidiactl") else "osmesa"
    if os.environ["MUJOCO_GL"] == "osmesa":
        os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
from collections.abc import Callable, Sequence  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from mjxassembly import kinematics, scene, spatial  # noqa: E402
from mjxassembly.envs.installation_task import HARDWARE  # noqa: E402

__all__ = [
    "Trajectory",
    "SceneRenderer",
    "pick_and_place_trajectory",
    "rollout_trajectory",
    "render_trajectory",
    "write_video",
    "main",
]

PARK = np.array([0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0])
"""A UR5e "candle" configuration (upper arm and forearm straight up): both arms start and
end here, out of each other's way (joint angles are relative to each arm's base)."""


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """A kinematic trajectory of the installation scene, one row per frame.

    Attributes:
      qpos: [T, nq] joint positions (rad).
      mocap_pos: [T, nmocap, 3], mocap_quat: [T, nmocap, 4] hardware poses.
      phase: [T] int, index into ``phases``.
      phases: names of the segments (e.g. ``"ramp: LIN down to grip"``).
      ok: every IK solve and LIN of the trajectory succeeded.
      dt: time between frames (s).
    """

    qpos: np.ndarray
    mocap_pos: np.ndarray
    mocap_quat: np.ndarray
    phase: np.ndarray
    phases: tuple[str, ...]
    ok: bool
    dt: float

    def __len__(self) -> int:
        return int(self.qpos.shape[0])


def _pose(mat_or_pos, rot):
    return np.asarray(mat_or_pos, np.float64), np.asarray(rot, np.float64)


def pick_and_place_trajectory(
    env,
    hardware: Sequence[str] = HARDWARE,
    lift: float = 0.12,
    ptp_steps: int = 60,
    lin_steps: int = 30,
    dt: float = 0.032,
) -> Trajectory:
    """Pick-and-place of the hardware (Sec. 3.1.5, Fig. 13) as joint and mocap trajectories.

    For each hardware in ``hardware`` order (the thesis' ramp, hinge track, operator), starting
    with every hardware in storage and UR5e-1 parked: PTP to ``lift`` above the part's handling
    point, LIN down until the cup touches it, grip (the part then moves rigidly with the tool),
    LIN up, PTP to ``lift`` above the handling point of the final pose, LIN down, release, LIN
    up; finally PTP back to the park configuration. Installed parts stay on the frame. UR5e-2
    stays parked. The handling point and cup orientation are those of the screw-and-handle
    task (the approach point of the hardware, cup axis along the inward surface normal).

    Args:
      env: an :class:`~mjxassembly.envs.installation.InstallationEnv` (its scene geometry and
        UR5e-1 chain are used).
      hardware: which parts, in order.
      lift: clearance above the handling point for the PTP segments (m).
      ptp_steps, lin_steps: frames per PTP and per LIN segment.
      dt: time between frames (s).

    Returns:
      :class:`Trajectory`.

    Raises:
      ValueError: an unknown hardware name or non-positive sizes.
    """
    for h in hardware:
        if h not in HARDWARE:
            raise ValueError(f"unknown hardware {h!r}; expected names from {HARDWARE}")
    if not lift > 0 or ptp_steps < 2 or lin_steps < 2 or not dt > 0:
        raise ValueError("lift and dt must be > 0, ptp_steps and lin_steps >= 2")
    geo, chain = env._geo, env.chain1
    solve = jax.jit(lambda q0, p, r: kinematics.solve_ik(chain, q0, p, r, kinematics.SolveConfig(max_iters=300)))
    lin = jax.jit(lambda q0, p, r: kinematics.lin(chain, q0, (p, r), lin_steps))
    fk = jax.jit(lambda q: kinematics.fk(chain, q))

    nq = env.physics.nq
    park1 = park2 = PARK
    mocap_pos = np.array(geo.mocap_pos0, np.float64)
    mocap_quat = np.array(geo.mocap_quat0, np.float64)
    mocap_pos[geo.hw_mocap] = geo.storage_pos
    mocap_quat[geo.hw_mocap] = geo.storage_quat

    rows_q, rows_mp, rows_mq, rows_phase, phases = [], [], [], [], []
    ok = True
    q = park1.copy()
    carried = None  # (mocap index, hardware pose in the tool frame)

    def emit(q_traj, name):
        phases.append(name)
        for qk in np.asarray(q_traj, np.float64):
            if carried is not None:
                k, rel_pos, rel_rot = carried
                p, r = (np.asarray(x, np.float64) for x in fk(jnp.asarray(qk, jnp.float32)))
                mocap_pos[k] = p + r @ rel_pos
                quat = np.empty(4)
                mujoco.mju_mat2Quat(quat, (r @ rel_rot).reshape(-1))
                mocap_quat[k] = quat
            qpos = np.zeros(nq)
            qpos[geo.ur1_qpos] = qk
            qpos[geo.ur2_qpos] = park2
            rows_q.append(qpos)
            rows_mp.append(mocap_pos.copy())
            rows_mq.append(mocap_quat.copy())
            rows_phase.append(len(phases) - 1)

    def handling_pose(k, pos, quat):
        """Cup pose at the handling point of hardware ``k`` placed at ``(pos, quat)``."""
        rot = np.asarray(spatial.quat_to_mat(jnp.asarray(quat, jnp.float32)), np.float64)
        tool_p, tool_r = env._tool_pose(k, jnp.asarray(pos, jnp.float32), jnp.asarray(rot, jnp.float32),
                                        jnp.zeros(3), jnp.zeros(3))
        return np.asarray(tool_p, np.float64), np.asarray(tool_r, np.float64), -np.asarray(tool_r)[:, 2], rot

    # PTP targets solved from the current configuration first; where that local solve does not
    # converge (it can fold into the elbow's limit, e.g. with ``ur1_setback``), from the env's
    # per-hardware approach seeds and the home pose, keeping the converged solution nearest
    # the current configuration.
    fallbacks = jnp.asarray(np.concatenate([env._seeds1, np.asarray(scene.HOME_Q, np.float32)[None]]))
    solve_many = jax.jit(jax.vmap(
        lambda q0, p, r: kinematics.solve_ik(chain, q0, p, r, kinematics.SolveConfig(max_iters=300)),
        (0, None, None)))

    def move_ptp(q_from, p, r, name):
        nonlocal ok
        p, r = jnp.asarray(p, jnp.float32), jnp.asarray(r, jnp.float32)
        q_to, solved, _ = solve(jnp.asarray(q_from, jnp.float32), p, r)
        if not bool(solved):
            qs, oks, _ = solve_many(fallbacks, p, r)
            qs, oks = np.asarray(qs), np.asarray(oks)
            if oks.any():
                dist = np.where(oks, np.abs(qs - np.asarray(q_from)).sum(axis=1), np.inf)
                q_to, solved = jnp.asarray(qs[int(np.argmin(dist))]), True
        ok &= bool(solved)
        emit(kinematics.ptp(jnp.asarray(q_from), q_to, ptp_steps), name)
        return np.asarray(q_to, np.float64)

    def move_lin(q_from, p, r, name):
        nonlocal ok
        q_traj, solved, _ = lin(jnp.asarray(q_from, jnp.float32), jnp.asarray(p, jnp.float32), jnp.asarray(r, jnp.float32))
        ok &= bool(solved)
        emit(q_traj, name)
        return np.asarray(q_traj[-1], np.float64)

    emit(np.repeat(park1[None], 2, axis=0), "start")
    for h in hardware:
        k = HARDWARE.index(h)
        m = geo.hw_mocap[k]
        grip_p, grip_r, n_store, store_rot = handling_pose(k, geo.storage_pos[k], geo.storage_quat[k])
        place_p, place_r, n_final, _ = handling_pose(k, geo.final_pos[k], geo.final_quat[k])
        q = move_ptp(q, grip_p + lift * n_store, grip_r, f"{h}: PTP above storage")
        q = move_lin(q, grip_p, grip_r, f"{h}: LIN down to grip")
        tool_p, tool_r = (np.asarray(x, np.float64) for x in fk(jnp.asarray(q, jnp.float32)))
        carried = (m, tool_r.T @ (geo.storage_pos[k] - tool_p), tool_r.T @ store_rot)
        q = move_lin(q, grip_p + lift * n_store, grip_r, f"{h}: LIN up")
        q = move_ptp(q, place_p + lift * n_final, place_r, f"{h}: PTP above final pose")
        q = move_lin(q, place_p, place_r, f"{h}: LIN down to place")
        carried = None
        mocap_pos[m] = geo.final_pos[k]
        mocap_quat[m] = geo.final_quat[k]
        q = move_lin(q, place_p + lift * n_final, place_r, f"{h}: release, LIN up")
    emit(kinematics.ptp(jnp.asarray(q), jnp.asarray(park1), ptp_steps), "PTP to park")
    return Trajectory(
        qpos=np.asarray(rows_q),
        mocap_pos=np.asarray(rows_mp),
        mocap_quat=np.asarray(rows_mq),
        phase=np.asarray(rows_phase, np.int32),
        phases=tuple(phases),
        ok=ok,
        dt=dt,
    )


def rollout_trajectory(
    env,
    policy: Callable[[jax.Array, jax.Array], jax.Array] | None = None,
    key: jax.Array | None = None,
    n_steps: int = 200,
    curriculum: jax.Array | None = None,
) -> tuple[Trajectory, dict]:
    """Run ``policy(obs, key) -> action`` (None: uniform random actions) for ``n_steps``
    control steps of one env, with its auto-reset, its episodes drawn from the ``curriculum``
    vector (None: the env's default); returns the frames (one per control step, the state
    after each step) and per-step ``reward``, ``done`` and ``success`` arrays."""
    key = jax.random.PRNGKey(0) if key is None else key
    if policy is None:
        policy = lambda obs, k: jax.random.uniform(k, (env.action_size,), minval=-1.0, maxval=1.0)  # noqa: E731

    def body(state, k):
        state = env.step(state, policy(state.obs, k))
        out = (state.data.qpos, state.data.mocap_pos, state.data.mocap_quat,
               state.reward, state.done, state.metrics["success"])
        return state, out

    key_reset, key_run = jax.random.split(key)
    state = jax.jit(env.reset)(key_reset, curriculum)
    _, (qpos, mpos, mquat, reward, done, success) = jax.jit(
        lambda s, ks: jax.lax.scan(body, s, ks))(state, jax.random.split(key_run, n_steps))
    episode = np.concatenate([[0], np.cumsum(np.asarray(done)[:-1] > 0)]).astype(np.int32)
    traj = Trajectory(
        qpos=np.asarray(qpos), mocap_pos=np.asarray(mpos), mocap_quat=np.asarray(mquat),
        phase=episode, phases=tuple(f"episode {i}" for i in range(int(episode.max()) + 1)),
        ok=True, dt=env.dt)
    return traj, {"reward": np.asarray(reward), "done": np.asarray(done), "success": np.asarray(success)}


class SceneRenderer:
    """``mujoco.Renderer`` with a fixed camera looking at the two-arm workstation."""

    def __init__(self, mj_model: mujoco.MjModel, width: int = 640, height: int = 480,
                 lookat=(-0.15, 0.2, 0.15), distance: float = 1.7, azimuth: float = 235.0,
                 elevation: float = -30.0):
        try:
            self._renderer = mujoco.Renderer(mj_model, height, width)
        except Exception as err:  # the GL back end raises several unrelated types
            raise RuntimeError(
                "mujoco.Renderer could not create an OpenGL context "
                f"(MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r}): set MUJOCO_GL=egl on a GPU "
                "machine or MUJOCO_GL=osmesa on a CPU (apt-get install libosmesa6) before "
                f"MuJoCo is imported. Original error: {type(err).__name__}: {err}") from err
        self.model = mj_model
        self._data = mujoco.MjData(mj_model)
        self.camera = mujoco.MjvCamera()
        self.camera.lookat[:] = lookat
        self.camera.distance = distance
        self.camera.azimuth = azimuth
        self.camera.elevation = elevation
        # the arms and tools are capsules in geom group 3 (collision geoms, no meshes)
        self.option = mujoco.MjvOption()
        self.option.geomgroup[:] = 1

    def frame_at(self, qpos, mocap_pos, mocap_quat) -> np.ndarray:
        """RGB image [height, width, 3] uint8 of the scene at one configuration."""
        d = self._data
        d.qpos[:] = qpos
        d.mocap_pos[:] = mocap_pos
        d.mocap_quat[:] = mocap_quat
        mujoco.mj_forward(self.model, d)
        self._renderer.update_scene(d, self.camera, self.option)
        return self._renderer.render()

    def frame(self, data) -> np.ndarray:
        """Frame of a (single-env) :class:`mjxassembly.physics.PhysicsState`."""
        return self.frame_at(np.asarray(data.qpos), np.asarray(data.mocap_pos), np.asarray(data.mocap_quat))

    def close(self):
        self._renderer.close()


def render_trajectory(mj_model, traj: Trajectory, width=640, height=480, every: int = 1) -> list[np.ndarray]:
    """Frames of every ``every``-th row of a :class:`Trajectory`."""
    renderer = SceneRenderer(mj_model, width, height)
    try:
        return [renderer.frame_at(traj.qpos[i], traj.mocap_pos[i], traj.mocap_quat[i])
                for i in range(0, len(traj), every)]
    finally:
        renderer.close()


def write_video(frames: Sequence[np.ndarray], path: str, fps: float) -> None:
    """Write frames to ``path`` (``.mp4`` needs imageio-ffmpeg; ``.gif`` works without)."""
    import imageio

    if not frames:
        raise ValueError("no frames to write")
    if path.endswith(".gif"):
        imageio.mimsave(path, list(frames), duration=1.0 / fps)
    else:
        imageio.mimsave(path, list(frames), fps=fps, macro_block_size=1)


def main(argv: Sequence[str] | None = None) -> int:
    """CLI: ``pickplace`` or ``rollout`` to a video file."""
    parser = argparse.ArgumentParser(prog="python -m mjxassembly.render", description=__doc__.split("\n")[0])
    parser.add_argument("what", choices=("pickplace", "rollout"))
    parser.add_argument("--out", required=True, help="video path (.mp4 or .gif)")
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--hardware", nargs="+", default=list(HARDWARE), choices=HARDWARE,
                        help="pickplace: the hardware carried; rollout --run: the first of these "
                             "that the stage trains")
    parser.add_argument("--steps", type=int, default=200, help="rollout: control steps")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--every", type=int, default=2, help="render every n-th frame")
    parser.add_argument("--run", help="rollout: a train.py run dir whose trained policy acts "
                        "(default: uniform random actions)")
    parser.add_argument("--stage", default="final",
                        help="rollout --run: curriculum stage the episodes come from (a name, "
                             "'current' or 'final'; default final)")
    from mjxassembly.runs import add_ur1_setback_argument

    add_ur1_setback_argument(parser, "without --run only (a run keeps its own)")
    parser.add_argument("--stochastic", action="store_true",
                        help="rollout --run: sample actions instead of the policy's mean")
    args = parser.parse_args(argv)

    policy = vector = None
    if args.run is None:
        from mjxassembly.envs.installation import InstallationConfig, InstallationEnv

        try:
            env = InstallationEnv(InstallationConfig(engine="c", ur1_setback=args.ur1_setback))
        except ValueError as e:
            parser.error(str(e))
    else:
        if args.what != "rollout":
            parser.error("--run goes with rollout")
        if args.ur1_setback:
            parser.error("--ur1-setback goes without --run (a run keeps the station it trained in)")
        from mjxassembly import runs

        run = runs.load_run(args.run, engine="c")
        if run.curriculum is None:
            parser.error(f"{args.run} did not train the installation task")
        env = run.env
        vectors = runs.stage_vectors(run, args.stage)
        wanted = [h for h in args.hardware if h in vectors]
        if not wanted:
            parser.error(f"stage {args.stage} of {args.run} trains {', '.join(vectors)}, not "
                         f"{', '.join(args.hardware)}")
        vector = vectors[wanted[0]]
        policy = run.policy if args.stochastic else (lambda obs, k: run.policy(obs))
        print(f"rollout: {args.run} @ env step {run.step}, stage {args.stage}, {wanted[0]}")
    if args.what == "pickplace":
        traj = pick_and_place_trajectory(env, args.hardware)
        if not traj.ok:
            print("warning: an IK solve of the pick-and-place sequence did not converge", file=sys.stderr)
    else:
        traj, stats = rollout_trajectory(env, policy, key=jax.random.PRNGKey(args.seed),
                                         n_steps=args.steps, curriculum=vector)
        print(f"rollout: {int(stats['done'].sum())} episodes ended, {int(stats['success'].sum())} successes")
    frames = render_trajectory(env.mj_model, traj, args.width, args.height, every=args.every)
    write_video(frames, args.out, fps=1.0 / (traj.dt * args.every))
    print(f"wrote {len(frames)} frames to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
