r"""Counter-based normal deviates: the numbers of one mesh cell at one step are a function of
(seed, step, stream, the cell's key) alone, so each rank draws only its own cells (no gather,
no O(global cells) work per step) and any partition gets the same numbers for the same cell.

A key row (the cell's sorted input vertex indices, noise.cell_input_keys) and the words
(seed, step, stream) are folded into one 64-bit state by the SplitMix64 finaliser (Steele,
Lea & Flood 2014: a bijective avalanche mixer; every input bit flips each output bit with
probability ~1/2), the state's successors give independent 53-bit uniforms, and Box-Muller
turns pairs of them into normals.  Vectorised over cells with numpy's wrapping uint64
arithmetic; no dolfinx.
"""
import numpy as np

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)  # the SplitMix64 increment (2^64 / golden ratio)
_M1, _M2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = (np.uint64(s) for s in (30, 27, 31, 11))


def _mix(z):
    """SplitMix64's finaliser on a uint64 array (a bijection of 64-bit words)."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


def _fold(state, words):
    """state <- mix(state + golden + word) for each word (arrays broadcast over cells)."""
    for w in words:
        state = _mix(state + _GOLDEN + np.asarray(w).astype(np.uint64))
    return state


def cell_normals(keys, words, count):
    """(cells, count) standard normals for int64 key rows (cells, k) and integer ``words``."""
    keys = np.asarray(keys, dtype=np.int64)
    with np.errstate(over="ignore"):
        state = _fold(np.zeros(len(keys), dtype=np.uint64), [int(w) % 2 ** 64 for w in words])
        state = _fold(state, keys.T.astype(np.uint64))
        pairs = (count + 1) // 2
        bits = [_mix(state + _GOLDEN * np.uint64(j + 1)) for j in range(2 * pairs)]
    uniforms = [(b >> _S11).astype(np.float64) * 2.0 ** -53 for b in bits]  # in [0, 1)
    out = np.empty((len(keys), 2 * pairs))
    for p in range(pairs):
        radius = np.sqrt(-2.0 * np.log1p(-uniforms[2 * p]))  # 1 - u in (0, 1]: finite
        angle = 2.0 * np.pi * uniforms[2 * p + 1]
        out[:, 2 * p], out[:, 2 * p + 1] = radius * np.cos(angle), radius * np.sin(angle)
    return out[:, :count]
