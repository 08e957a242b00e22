"""The 2-DoF reacher of paper §4.1, simulated in pybullet."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

#: Lengths of the two links (paper §4.1; pybullet's ``mjcf/reacher.xml``).
LINK_LENGTHS = (0.1, 0.11)
#: Joint-angle change per unit action, dθ = 0.05·a (paper §4.1).
ACTION_GAIN = 0.05
#: Elbow limit of the roboschool/pybullet model (the paper writes [-π, π]).
ELBOW_LIMIT = 3.0
#: α of the sparse reward, eq. 7.
SPARSE_ALPHA = 100.0
#: Weight of the action cost r_env = −w‖a‖. The paper writes −‖a_t‖; with a ∈ [-1, 1]² that
#: cost equals what a step gains in distance over a 100-step horizon, and DDPG does not
#: learn (see the book's deviations). 0.05 makes it the cost of the commanded angle change,
#: −‖dθ‖ in radians.
ACTION_COST_WEIGHT = 0.05
#: Fixed target of §4.1.1.
FIXED_TARGET = (0.1, 0.1)
#: Largest end-effector distance to the fixed target: the arm's reach plus |p_tgt|.
MAX_DISTANCE = sum(LINK_LENGTHS) + float(np.hypot(*FIXED_TARGET))

# -- the hand-designed rewards of §4.1.1 ------------------------------------------------


def action_cost(action: np.ndarray, weight: float) -> np.ndarray:
    """``r_env = −w‖a‖₂`` (§4.1.1 with w = 1; see :data:`ACTION_COST_WEIGHT`),
    ``(..., act_dim)`` → ``(...)``."""
    return -weight * np.linalg.norm(np.asarray(action, dtype=np.float64), axis=-1)


def dense_reward(distance: np.ndarray, action: np.ndarray, weight: float) -> np.ndarray:
    """Eq. 6: ``−‖p_ee − p_tgt‖ + r_env``."""
    return -np.asarray(distance) + action_cost(action, weight)


def sparse_reward(
    distance: np.ndarray, action: np.ndarray, weight: float, alpha: float = SPARSE_ALPHA
) -> np.ndarray:
    """Eq. 7: ``−tanh(α‖p_ee − p_tgt‖) + r_env`` (the paper's α = 100)."""
    return -np.tanh(alpha * np.asarray(distance)) + action_cost(action, weight)


_ARM_JOINTS = (0, 2)  # joint0 (shoulder) and joint1 (elbow) of the arm body
_FINGERTIP_LINK = 4


def _import_pybullet():
    """pybullet, imported on first use with its C-level banner on stderr silenced (so a CLI
    error stays one line)."""
    import os
    import sys

    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 2)
            import pybullet
    finally:
        os.dup2(saved, 2)
        os.close(saved)
    return pybullet


def forward_kinematics(theta1: np.ndarray, theta2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Elbow and end-effector positions.

    Args:
        theta1, theta2: joint angles, any matching shapes ``(...)``.

    Returns:
        ``(p2, p_ee)``, each of shape ``(..., 2)``.
    """
    l1, l2 = LINK_LENGTHS
    p2 = np.stack([l1 * np.cos(theta1), l1 * np.sin(theta1)], axis=-1)
    p_ee = p2 + np.stack([l2 * np.cos(theta1 + theta2), l2 * np.sin(theta1 + theta2)], axis=-1)
    return p2, p_ee


def draw_reacher(theta: np.ndarray, target: Any, size: int = 240) -> np.ndarray:
    """An ``(size, size, 3)`` uint8 picture of the arm (blue), end effector (green) and
    target (red), as the paper's Fig. 1 (drawn off-screen: pyplot is not touched)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    p2, p_ee = forward_kinematics(theta[0], theta[1])
    fig = Figure(figsize=(size / 80, size / 80), dpi=80)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes([0, 0, 1, 1])
    ax.plot([0, p2[0], p_ee[0]], [0, p2[1], p_ee[1]], "-", color="tab:blue", lw=4)
    ax.plot(*p_ee, "o", color="tab:green", ms=7)
    ax.plot(*target, "o", color="red", ms=6)
    ax.set_xlim(-0.3, 0.3)
    ax.set_ylim(-0.3, 0.3)
    ax.set_aspect("equal")
    ax.axis("off")
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


class ReacherFixedEnv(gym.Env):
    """Reach a fixed point with a two-link planar arm (paper §4.1.1).

    ## Description
    The roboschool reacher (links 0.1 and 0.11, pybullet's ``mjcf/reacher.xml``) with
    joint-angle control: each step commands θ ← θ + 0.05·a and pybullet's position
    controller tracks it within the step. The end effector must reach the target
    ``(0.1, 0.1)``.

    ## Action space
    ``Box(-1, 1, (2,), float32)``: the change of (shoulder, elbow) angle in units of
    0.05 rad; values outside [-1, 1] are clipped. The elbow stops at ±3.0 rad.

    ## Observation space
    ``Box((9,), float32)``, exactly the state of §4.1.1:
    ``[p2 (2), θ2, θ̇1, θ̇2, p_tgt (2), p_ee − p_tgt (2)]`` where ``p2`` is the elbow
    position and θ̇ = θ_t − θ_{t−1} (the paper's definition of the joint velocity).

    ## Rewards
    ``reward="dense"`` (eq. 6): ``−‖p_ee − p_tgt‖ + r_env``; ``reward="sparse"`` (eq. 7):
    ``−tanh(α‖p_ee − p_tgt‖) + r_env`` with α = 100. In both ``r_env = −w‖a‖``, the
    action cost of §4.1.1, with ``w = action_cost_weight`` (the paper: 1; default 0.05,
    i.e. the norm of the commanded angle change dθ). ``info`` has ``distance``,
    ``action_cost`` (r_env) and ``p_ee``.

    ## Starting state
    Shoulder angle uniform in [-π, π], elbow uniform in [-3, 3], velocities zero.

    ## Episode end
    Never terminates; truncated after 500 steps by the registration's ``max_episode_steps``.

    ## Arguments
    ``reward``: ``"dense"`` or ``"sparse"``. ``action_cost_weight``: ``w`` above.
    ``sparse_alpha``: α of the sparse reward (eq. 7; the paper's 100).
    ``render_mode``: ``None`` or ``"rgb_array"``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        reward: str = "dense",
        action_cost_weight: float = ACTION_COST_WEIGHT,
        render_mode: str | None = None,
        sparse_alpha: float = SPARSE_ALPHA,
    ) -> None:
        if reward not in ("dense", "sparse"):
            raise ValueError(f"reward must be 'dense' or 'sparse', got {reward!r}")
        if not action_cost_weight >= 0:
            raise ValueError(f"action_cost_weight must be >= 0, got {action_cost_weight!r}")
        self.action_cost_weight = float(action_cost_weight)
        if not sparse_alpha > 0:
            raise ValueError(f"sparse_alpha must be > 0, got {sparse_alpha!r}")
        self.sparse_alpha = float(sparse_alpha)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.reward_kind = reward
        self.render_mode = render_mode
        self.target = np.asarray(FIXED_TARGET, dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        # bounds are loose but finite: positions lie within 1 of the origin, angles and
        # per-step angle changes within π
        high = np.array([1, 1, np.pi, np.pi, np.pi, 1, 1, 1, 1], dtype=np.float32)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        import pybullet_data

        self._pb = pybullet = _import_pybullet()
        self._client = pybullet.connect(pybullet.DIRECT)
        bodies = pybullet.loadMJCF(
            pybullet_data.getDataPath() + "/mjcf/reacher.xml", physicsClientId=self._client
        )
        self._arm = next(
            b for b in bodies if pybullet.getNumJoints(b, physicsClientId=self._client) == 5
        )
        for j in _ARM_JOINTS:  # free the joints of the default velocity motors
            pybullet.setJointMotorControl2(
                self._arm, j, pybullet.VELOCITY_CONTROL, force=0, physicsClientId=self._client
            )
        self._theta = np.zeros(2)
        self._theta_dot = np.zeros(2)

    state_dim = 9

    # -- simulation -------------------------------------------------------------
    def _set_joints(self, theta: np.ndarray) -> None:
        for j, angle in zip(_ARM_JOINTS, theta):
            self._pb.resetJointState(self._arm, j, float(angle), 0.0, physicsClientId=self._client)

    def _read_joints(self) -> np.ndarray:
        states = self._pb.getJointStates(self._arm, _ARM_JOINTS, physicsClientId=self._client)
        return np.array([s[0] for s in states])

    def _end_effector(self) -> np.ndarray:
        link = self._pb.getLinkState(
            self._arm, _FINGERTIP_LINK, computeForwardKinematics=True, physicsClientId=self._client
        )
        return np.asarray(link[0][:2])

    def _state(self, p_ee: np.ndarray) -> np.ndarray:
        # forward_kinematics' elbow for one arm, without its array stacking (the same
        # floats: an env step's Python overhead is most of its cost)
        l1, theta1 = LINK_LENGTHS[0], self._theta[0]
        p2 = (l1 * np.cos(theta1), l1 * np.sin(theta1))
        return np.concatenate(
            [p2, self._theta[1:], self._theta_dot, self.target, p_ee - self.target]
        ).astype(np.float32)

    def _observe(self, r_env: float) -> tuple[np.ndarray, dict[str, Any]]:
        """The observation and info of the arm as it is (one forward-kinematics query)."""
        p_ee = self._end_effector()
        info = {
            "distance": float(np.linalg.norm(p_ee - self.target)),
            "action_cost": r_env,
            "p_ee": p_ee,
        }
        return self._state(p_ee), info

    # -- gymnasium API ----------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._theta = np.array(
            [
                self.np_random.uniform(-np.pi, np.pi),
                self.np_random.uniform(-ELBOW_LIMIT, ELBOW_LIMIT),
            ]
        )
        self._theta_dot = np.zeros(2)
        self._set_joints(self._theta)
        return self._observe(0.0)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(2), -1.0, 1.0)
        command = self._theta + ACTION_GAIN * a
        command[1] = min(max(command[1], -ELBOW_LIMIT), ELBOW_LIMIT)  # np.clip's value
        self._pb.setJointMotorControlArray(
            self._arm,
            _ARM_JOINTS,
            self._pb.POSITION_CONTROL,
            targetPositions=command.tolist(),
            positionGains=[1.0, 1.0],
            physicsClientId=self._client,
        )
        self._pb.stepSimulation(physicsClientId=self._client)
        theta = self._read_joints()
        self._theta_dot = theta - self._theta
        self._theta = theta
        r_env = action_cost(a, self.action_cost_weight)
        obs, info = self._observe(float(r_env))
        # eq. 6 / eq. 7 (dense_reward, sparse_reward) on the r_env just computed
        d = np.float64(info["distance"])
        reward = -d if self.reward_kind == "dense" else -np.tanh(self.sparse_alpha * d)
        return obs, float(reward + r_env), False, False, info

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return draw_reacher(self._theta, self.target)

    def close(self) -> None:
        if getattr(self, "_client", None) is not None and self._pb.isConnected(self._client):
            self._pb.disconnect(self._client)
        self._client = None


def states_at_end_effector(
    points: np.ndarray,
    k: int,
    rng: np.random.Generator,
    velocities: np.ndarray | None = None,
    target: tuple[float, float] = FIXED_TARGET,
) -> np.ndarray:
    """States of the fixed-target reacher whose end effector is at each point (Fig. 3).

    For each point, ``k`` states: either inverse-kinematics solution (elbow up or down)
    and joint velocities drawn from ``velocities`` (rows of an ``(M, 2)`` array, e.g. the
    demonstrations'), or uniform in [-0.05, 0.05] (one full action's angle change) if
    ``None``.

    Args:
        points: ``(G, 2)`` end-effector positions within reach.
        k: states per point.
        rng: the random generator.
        velocities: the joint velocities to draw from.

    Returns:
        ``(G, k, 9)`` float32 states laid out as the observation.
    """
    points = np.asarray(points, dtype=np.float64)
    l1, l2 = LINK_LENGTHS
    r2 = np.clip((points**2).sum(1), (l2 - l1) ** 2, (l1 + l2) ** 2)
    c2 = np.clip((r2 - l1**2 - l2**2) / (2 * l1 * l2), np.cos(ELBOW_LIMIT), 1.0)
    sign = rng.choice([-1.0, 1.0], size=(len(points), k))
    theta2 = sign * np.arccos(c2)[:, None]
    theta1 = np.arctan2(points[:, 1], points[:, 0])[:, None] - np.arctan2(
        l2 * np.sin(theta2), l1 + l2 * np.cos(theta2)
    )
    p2, p_ee = forward_kinematics(theta1, theta2)
    if velocities is None:
        vel = rng.uniform(-ACTION_GAIN, ACTION_GAIN, size=(len(points), k, 2))
    else:
        vel = np.asarray(velocities)[rng.integers(0, len(velocities), size=(len(points), k))]
    tgt = np.broadcast_to(np.asarray(target), p2.shape)
    return np.concatenate([p2, theta2[..., None], vel, tgt, p_ee - tgt], -1).astype(np.float32)


#: Side of the square the random target is drawn from (§4.1.2), reachable or not.
RANDOM_TARGET_RANGE = 0.27


class ReacherRandomEnv(ReacherFixedEnv):
    """Reach a random point with the same arm (paper §4.1.2).

    ## Description
    As :class:`ReacherFixedEnv`, but the target is drawn uniformly from
    [-0.27, 0.27]² at every reset (points out of the arm's reach of 0.21 included), and
    the state no longer holds the end effector's position relative to the target.

    ## Action space
    ``Box(-1, 1, (2,), float32)``, as the fixed reacher.

    ## Observation space
    ``Box((7,), float32)``: ``[p2 (2), θ2, θ̇1, θ̇2, p_tgt (2)]`` (§4.1.2).

    ## Rewards
    As the fixed reacher: dense (eq. 12) or sparse (eq. 13) with r_env = −w‖a‖.

    ## Starting state
    Joints as the fixed reacher; target uniform in [-0.27, 0.27]².

    ## Episode end
    Never terminates; truncated after 400 steps by the registration.

    ## Arguments
    As :class:`ReacherFixedEnv`.
    """

    state_dim = 7

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        high = np.array([1, 1, np.pi, np.pi, np.pi, 1, 1], dtype=np.float32)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)

    def _state(self, p_ee: np.ndarray) -> np.ndarray:
        return super()._state(p_ee)[:7]

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        gym.Env.reset(self, seed=seed)
        self.target = self.np_random.uniform(-RANDOM_TARGET_RANGE, RANDOM_TARGET_RANGE, 2)
        return super().reset(seed=None, options=options)


#: the ids this module registers (collected by ``rse.envs``): id → (entry point, the
#: episode length the paper uses)
REGISTRATION = {
    "rse/ReacherFixed-v0": ("rse.envs.reacher:ReacherFixedEnv", 500),  # §4.1.1
    "rse/ReacherRandom-v0": ("rse.envs.reacher:ReacherRandomEnv", 400),  # §4.1.2
}
