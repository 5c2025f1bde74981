"""Kernel state arrays of a lattice state (for the tests of the env kernels)."""

from __future__ import annotations

import math

import numpy as np

from micromanip_env.envs import _step_kernels as kern
from micromanip_env.lattice import LatticeState


def kernel_arrays(state: LatticeState, theta_goal: float) -> tuple[np.ndarray, np.ndarray]:
    """The ``(st, fs)`` arrays of :mod:`micromanip_env.envs._step_kernels` holding ``state``
    with goal ``theta_goal`` rad (the inverse of ``LatticeEngine.to_state``; not refreshed)."""
    st = np.zeros(kern.N_INTS, dtype=np.int64)
    st[kern.K] = state.k
    st[kern.C0 : kern.C0 + 3] = [-1 if j is None else int(j) for j in state.contacts]
    st[kern.P0 : kern.P0 + 3] = [kern.IN_CONTACT if p is None else int(p) for p in state.parks]
    st[kern.RESTING] = int(state.resting)
    fs = np.zeros(kern.N_FLOATS)
    fs[kern.THETA], fs[kern.GOAL], fs[kern.QUALITY] = state.theta, theta_goal, -math.inf
    return st, fs
