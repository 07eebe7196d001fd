"""Counter-based random numbers: every draw is a hash of (trial seed, robot, tick, stream, index).

The world's noise is not drawn from generators that advance: a reading's noise is a pure
function of who reads, when, and which stream (gas, anemometer, pose, laser, odour patch). So:

* one seed and one command sequence give bit-identical observations;
* a robot's readings never depend on how many other robots exist or in which order they are
  stepped (adding a robot perturbs nobody);
* thousands of robots and several trials draw in one vectorised numpy pass, with no Python
  loop over robots (the batch engine's requirement).

The hash is SplitMix64's finaliser (Steele, Lea & Flood 2014), applied in three rounds that fold
in the trial key, the robot key and the counter; uniforms take its top 53 bits, normals are the
inverse normal CDF of a uniform (scipy.special.ndtri). It is a noise source for a simulator, not
a cryptographic generator.
"""

from __future__ import annotations

import hashlib

import numpy as np
from scipy.special import ndtri

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31 = np.uint64(30), np.uint64(27), np.uint64(31)

#: the world's streams (stable numbers: changing one changes every run's noise)
PATCH, GAS, WIND, POSE, LASER, WIND_MEANDER = 1, 2, 3, 4, 5, 6


def mix(x) -> np.ndarray:
    """SplitMix64's finaliser on uint64 arrays (wrapping arithmetic)."""
    z = np.asarray(x, dtype=np.uint64) + _GOLDEN
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


def trial_key(seed: int) -> np.uint64:
    """A 64-bit key of a trial's seed (any integer >= 0)."""
    digest = hashlib.sha256(b"swarmd-trial:" + str(int(seed)).encode()).digest()
    return np.uint64(int.from_bytes(digest[:8], "little"))


def robot_key(robot_id: str) -> np.uint64:
    """A 64-bit key of a robot id, so each robot's noise depends on its name only."""
    digest = hashlib.sha256(b"swarmd-robot:" + robot_id.encode("utf-8")).digest()
    return np.uint64(int.from_bytes(digest[:8], "little"))


def _bits(trials, robots, tick: int, stream: int, count: int) -> np.ndarray:
    """(B, N, count) uint64 hashes."""
    t = np.asarray(trials, dtype=np.uint64).reshape(-1, 1, 1)
    r = np.asarray(robots, dtype=np.uint64).reshape(1, -1, 1)
    counter = (np.uint64(tick) << np.uint64(24)) ^ (np.uint64(stream) << np.uint64(16))
    idx = np.arange(count, dtype=np.uint64).reshape(1, 1, -1) ^ counter
    return mix(mix(mix(t) ^ r) ^ idx)


def uniforms(trials, robots, tick: int, stream: int, count: int = 1) -> np.ndarray:
    """(B, N, count) uniforms in the open interval (0, 1)."""
    b = _bits(trials, robots, tick, stream, count) >> np.uint64(11)
    return (b.astype(np.float64) + 0.5) * (1.0 / 9007199254740992.0)


def normals(trials, robots, tick: int, stream: int, count: int = 1) -> np.ndarray:
    """(B, N, count) standard normal draws."""
    return ndtri(uniforms(trials, robots, tick, stream, count))
