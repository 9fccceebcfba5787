"""Gymnasium environments of aviary's two task families.

``AviaryVectorEnv`` is a native ``gymnasium.vector.VectorEnv``: all sub-environments step in
Rust (physics in parallel, every view rendered in one batch) with the GIL released, and the
observation arrays are the Rust buffers themselves, not copies.

Observations (a dict; batched along a leading ``num_envs`` axis):

- ``rgb``: uint8 ``(H, W, 3)``, the first-person camera (drif's 128x96 at 84 degrees by default).
- ``state``: float32 ``(13,)``: ``x, y, z`` (world ENU, m), ``yaw, pitch, roll`` (rad),
  ``vx, vy, vz`` (world, m/s), ``wx, wy, wz`` (body FLU, rad/s), ``t`` (episode time, s).
- ``mask`` (``mask=True``): uint8 ``(H, W)``, 0 sky, then 1 ground, 2 landmark, 3 trunk,
  4 canopy, 5 leaves, 6 fruit.
- ``depth`` (``depth=True``): float32 ``(H, W)``, metres along the optical axis (0 = sky).
- ``instruction`` (arenas): the natural-language instruction.

Actions: arenas take drif's velocity command ``[v_forward m/s, yaw_rate rad/s, stop]``
(stop when ``stop > 0.5``); the orchard takes a pose increment ``[dx, dy, dz m, dyaw rad]`` in
the heading frame, reached at the end of the 0.1 s action period. Actions outside the box are
clipped; non-finite ones raise ``ValueError`` naming the entry.

Reward: metres of goal distance closed in the step, +10 on success, -5 on a crash, -0.01 per
step (``reward={...}`` changes the terms). Episodes end as aviary's do (success, crash,
missed stop, left the path or work area: ``terminated``; out of time or actions:
``truncated``), and the step that ends one carries ``info["episode_summary"]`` (outcome,
success, EMD, occlusion, goal distance, seed, return, ...). The next step of that
sub-environment resets it and ignores its action (``AutoresetMode.NEXT_STEP``).

Seeds: ``reset(seed=s)`` gives sub-environment ``i`` seed ``s + i`` (a list gives each its
own); a reset without a seed, or an autoreset, takes the next seed of that sub-environment's
sequence. The same seeds and actions give the same observations bit for bit.
"""

from __future__ import annotations

import json
import math
import string
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from aviary import _aviary

#: The registered environment ids and their world families.
ENV_IDS = {
    "aviary/ArenaCage-v0": "arena-cage",
    "aviary/ArenaLarge-v0": "arena-large",
    "aviary/Orchard-v0": "orchard",
}

#: Longest instruction the ``instruction`` space admits, characters.
INSTRUCTION_MAX_LENGTH = 2048
_CHARSET = frozenset(string.printable)


def _config(
    width: int,
    height: int,
    hfov_deg: float,
    mask: bool,
    depth: bool,
    scenarios: Sequence[str] | None,
    reward: dict[str, float] | None,
    config: dict[str, Any] | None,
) -> str:
    cfg: dict[str, Any] = dict(config or {})
    vision = dict(cfg.get("vision", {}))
    vision.setdefault(
        "intrinsics",
        {"width": int(width), "height": int(height), "hfov_rad": math.radians(hfov_deg)},
    )
    cfg["vision"] = vision
    cfg.setdefault("mask", bool(mask))
    cfg.setdefault("depth", bool(depth))
    if scenarios is not None:
        cfg["scenarios"] = list(scenarios)
    if reward is not None:
        cfg["reward"] = dict(reward)
    return json.dumps(cfg)


def _observation_space(native: Any) -> spaces.Dict:
    h, w = native.height, native.width
    d: dict[str, spaces.Space] = {
        "rgb": spaces.Box(0, 255, (h, w, 3), np.uint8),
        "state": spaces.Box(-np.inf, np.inf, (len(native.state_names),), np.float32),
    }
    if native.has_mask:
        d["mask"] = spaces.Box(0, len(native.class_names), (h, w), np.uint8)
    if native.has_depth:
        d["depth"] = spaces.Box(0.0, np.inf, (h, w), np.float32)
    if native.world.startswith("arena"):
        d["instruction"] = spaces.Text(INSTRUCTION_MAX_LENGTH, min_length=0, charset=_CHARSET)
    return spaces.Dict(d)


def _summary(text: str) -> dict[str, Any]:
    # Fields an episode lacks (EMD in the orchard, occlusion in arenas) are left out, so
    # the info masks say which sub-environments have them.
    return {k: v for k, v in json.loads(text).items() if v is not None}


def _seeds(seed: int | Sequence[int | None] | None, n: int) -> list[int | None]:
    if seed is None:
        return [None] * n
    if isinstance(seed, (int, np.integer)):
        if seed < 0:
            raise ValueError(f"seed: must be non-negative, got {seed}")
        return [int(seed) + i for i in range(n)]
    seeds = list(seed)
    if len(seeds) != n:
        raise ValueError(f"seed: needs one seed per sub-environment ({n}), got {len(seeds)}")
    for i, s in enumerate(seeds):
        if s is not None and (not isinstance(s, (int, np.integer)) or s < 0):
            raise ValueError(f"seed[{i}]: must be a non-negative integer or None, got {s!r}")
    return [None if s is None else int(s) for s in seeds]


class AviaryVectorEnv(VectorEnv):
    """``num_envs`` aviary episodes of one world family (see the module docs)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": ["rgb_array"]}

    def __init__(
        self,
        world: str,
        num_envs: int = 1,
        *,
        seed: int = 0,
        width: int = 128,
        height: int = 96,
        hfov_deg: float = 84.0,
        mask: bool = False,
        depth: bool = False,
        scenarios: Sequence[str] | None = None,
        reward: dict[str, float] | None = None,
        config: dict[str, Any] | None = None,
        render_mode: str | None = None,
    ):
        """``world``: ``arena-cage``, ``arena-large`` or ``orchard``. ``seed``: sub-environment
        ``i`` starts at ``seed + i``. ``scenarios`` (orchard): ``head-on``, ``hidden``,
        ``no-fruit``, one drawn per episode from its seed (default head-on and hidden).
        ``config``: any other ``VectorEnvConfig`` field (``arena``, ``orchard``,
        ``physics_dt_s``, ``vision.mount``, ``vision.randomisation``)."""
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode: {render_mode!r} is not None or 'rgb_array'")
        cfg = _config(width, height, hfov_deg, mask, depth, scenarios, reward, config)
        self._native = _aviary.NativeVectorEnv(world, int(num_envs), int(seed), cfg)
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        #: Sim time between actions and frames, seconds.
        self.action_period_s = self._native.action_period_s
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.action_period_s}
        self.world = world
        self.state_names = tuple(self._native.state_names)
        self.class_names = tuple(self._native.class_names)
        self.action_names = tuple(self._native.action_names)
        self.single_observation_space = _observation_space(self._native)
        self.single_action_space = spaces.Box(
            np.asarray(self._native.action_low, np.float32),
            np.asarray(self._native.action_high, np.float32),
            dtype=np.float32,
        )
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._last_rgb: np.ndarray | None = None
        #: The summaries (dicts) of the episodes that ended on the latest step, by
        #: sub-environment (``None`` where none ended).
        self.last_summaries: list[dict[str, Any] | None] = [None] * self.num_envs

    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """New episodes in every sub-environment (``options`` is not used)."""
        seeds = _seeds(seed, self.num_envs)
        if isinstance(seed, (int, np.integer)):
            super().reset(seed=int(seed))
        obs = self._native.reset(seeds)
        self._last_rgb = obs["rgb"]
        return obs, {}

    def step(
        self, actions: np.ndarray
    ) -> tuple[dict[str, Any], np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One action period in every sub-environment."""
        a = np.ascontiguousarray(actions, dtype=np.float32)
        if a.shape != self.action_space.shape:
            raise ValueError(f"actions: needs shape {self.action_space.shape}, got {a.shape}")
        obs, rewards, terminated, truncated, ended = self._native.step(a)
        infos: dict[str, Any] = {}
        self.last_summaries = [None if t is None else _summary(t) for t in ended]
        for i, summary in enumerate(self.last_summaries):
            if summary is not None:
                infos = self._add_info(infos, {"episode_summary": summary}, i)
        self._last_rgb = obs["rgb"]
        return obs, rewards.astype(np.float64), terminated, truncated, infos

    def render(self) -> tuple[np.ndarray, ...] | None:
        """The latest RGB frame of every sub-environment (``render_mode="rgb_array"``)."""
        if self.render_mode != "rgb_array" or self._last_rgb is None:
            return None
        return tuple(self._last_rgb)

    def close_extras(self, **kwargs: Any) -> None:
        self._native = None


class AviaryEnv(gym.Env):
    """One aviary episode at a time as a ``gymnasium.Env`` (``gymnasium.make``); the same
    observations, actions and rewards as one sub-environment of ``AviaryVectorEnv``."""

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, world: str, render_mode: str | None = None, **kwargs: Any):
        self._vec = AviaryVectorEnv(world, 1, render_mode=render_mode, **kwargs)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": self._vec.metadata["render_fps"]}
        self.observation_space = self._vec.single_observation_space
        self.action_space = self._vec.single_action_space
        self._done = False

    @staticmethod
    def _one(obs: dict[str, Any]) -> dict[str, Any]:
        return {k: v[0] for k, v in obs.items()}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        super().reset(seed=seed)
        obs, _ = self._vec.reset(seed=seed)
        self._done = False
        return self._one(obs), {}

    def step(self, action: np.ndarray) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        if self._done:
            raise RuntimeError("the episode has ended: call reset() before step()")
        obs, r, term, trunc, _ = self._vec.step(np.asarray(action, np.float32)[None])
        self._done = bool(term[0] or trunc[0])
        summary = self._vec.last_summaries[0]
        info = {} if summary is None else {"episode_summary": summary}
        return self._one(obs), float(r[0]), bool(term[0]), bool(trunc[0]), info

    def render(self) -> np.ndarray | None:
        frames = self._vec.render()
        return None if frames is None else frames[0]

    def close(self) -> None:
        self._vec.close()


def _vector_factory(world: str):
    def make(num_envs: int = 1, **kwargs: Any) -> AviaryVectorEnv:
        return AviaryVectorEnv(world, num_envs, **kwargs)

    return make


def _env_factory(world: str):
    def make(**kwargs: Any) -> AviaryEnv:
        return AviaryEnv(world, **kwargs)

    return make


def register_envs() -> None:
    """Registers :data:`ENV_IDS` with Gymnasium (done on ``import aviary``)."""
    for env_id, world in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point=_env_factory(world),
            vector_entry_point=_vector_factory(world),
        )
