"""Subspace primitives of the modal identification: PO-MOESP / CVA (input–output) and
SSI-COV (output-only, ERA on output correlations).

- **input–output (PO-MOESP / CVA, covariance form)**: :func:`moesp_gram` compresses a record
  into the Gram matrix of its stacked past/future windows (:func:`window_gram`), and
  :func:`moesp` projects the future outputs onto the past (inputs and outputs) given the
  future inputs; the column space of the weighted projection is the extended observability
  matrix, ``A`` follows by shift invariance (:func:`shift_invariance`). PO-MOESP:
  Verhaegen, "Identification of the deterministic part of MIMO state space models given in
  innovations form from input-output data", Automatica 30 (1994); CVA weighting: Larimore,
  "Canonical variate analysis in identification, filtering and adaptive control", IEEE CDC
  (1990); both in Van Overschee & De Moor, *Subspace Identification for Linear Systems*
  (1996). Consistent in open loop: the past is the instrument.
- **output-only (SSI-COV)**: the output correlations ``R_j = E[y_{k+j} y_kᵀ]``
  (:func:`correlations`, references: all outputs or a subset) behave like ``C A^{j-1} G``;
  the Eigensystem Realization Algorithm (:func:`era`; Juang & Pappa, J. Guidance 8 (1985))
  realizes them: block Hankel ``H0 = [R_{i+j+1}]``, ``H1 = [R_{i+j+2}]`` (i < rows,
  j < cols), ``H0 = U Σ Vᵀ``; for model order n, ``A = Σn^{-1/2} Unᵀ H1 Vn Σn^{-1/2}`` and
  ``C = (Un Σn^{1/2})[:n_out]``. Every order of a stabilization diagram comes from one SVD
  (Peeters & De Roeck, "Reference-based stochastic subspace identification for output-only
  modal analysis", Mech. Syst. Signal Process. 13 (1999)). References: all channels or a
  subset (:func:`select_references`, pivoted QR); per band the record is filtered and
  decimated first (:func:`lowpass_decimate`, causal Butterworth: exact poles).

Conventions: time series y (n_samples, n_out), u (n_samples, n_in), sample k at t = k·dt;
continuous poles ``s = ln(z)/dt``; a mode is a pole with Im s > 0, natural frequency |s|/2π,
damping ratio −Re s/|s|; its shape at the sensors ``φ = C ψ`` (n_out,), complex, unit norm,
largest entry real and positive. Channels are scaled to unit variance for the numerics and
the shapes are returned in the original units.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np
import scipy.linalg as sla
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray

from .errors import AnalysisError

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]
Progress = Callable[[str, float], None]

__all__ = [
    "ModalSet",
    "MoespGram",
    "correlations",
    "era",
    "lowpass_decimate",
    "modes_of",
    "moesp",
    "moesp_gram",
    "normalize_shapes",
    "select_references",
]


@dataclasses.dataclass(frozen=True)
class ModalSet:
    """The modes of one identified model (one model order of a stabilization diagram).

    Attributes:
        order: model order n (number of states).
        frequency_hz: (k,) natural frequencies of the oscillatory poles (Im s > 0).
        damping_ratio: (k,) damping ratios.
        shapes: (n_out, k) complex mode shapes at the sensors (unit norm).
        poles: (k,) continuous poles s (rad/s).
    """

    order: int
    frequency_hz: FloatArray
    damping_ratio: FloatArray
    shapes: ComplexArray
    poles: ComplexArray

    def __len__(self) -> int:
        return int(self.frequency_hz.shape[0])


def normalize_shapes(shapes: ComplexArray) -> ComplexArray:
    """Columns scaled to unit norm with the largest entry real and positive."""
    norm = np.linalg.norm(shapes, axis=0)
    out = shapes / np.where(norm > 0, norm, 1.0)[None, :]
    big = np.argmax(np.abs(out), axis=0)
    ph = out[big, np.arange(out.shape[1])]
    ph = np.where(np.abs(ph) > 0, ph, 1.0)
    res: ComplexArray = out * (np.abs(ph) / ph)[None, :]
    return res


def modes_of(a: FloatArray, c: FloatArray, dt: float, order: int,
             output_scale: FloatArray | None = None) -> ModalSet:
    """Oscillatory modes of the discrete model (a, c), sorted by frequency.

    Args:
        a: (n, n) discrete state matrix.
        c: (n_out, n) output matrix (scaled channels).
        dt: sampling period (s).
        order: the model order stored with the set.
        output_scale: channel scale to undo on the shapes (default 1): (n_out,) per
            channel, or an (n_out, n_out) matrix applied to them (e.g. an unwhitening).
    """
    z, vec = np.linalg.eig(a)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.log(z.astype(complex)) / dt
    keep = np.isfinite(s) & (s.imag > 1e-9 * np.maximum(np.abs(s), 1e-300))
    s, vec = s[keep], vec[:, keep]
    order_idx = np.argsort(np.abs(s), kind="stable")
    s, vec = s[order_idx], vec[:, order_idx]
    shapes = c @ vec
    if output_scale is not None:
        shapes = (output_scale[:, None] * shapes if output_scale.ndim == 1
                  else output_scale @ shapes)
    wn = np.abs(s)
    return ModalSet(order, wn / (2 * np.pi), -s.real / wn, normalize_shapes(shapes), s)


def channel_scales(x: FloatArray, what: str) -> FloatArray:
    """Standard deviation per channel; raises AnalysisError naming a constant channel."""
    sd = np.std(x, axis=0)
    bad = np.flatnonzero(~(sd > 0))
    if bad.size:
        msg = f"{what} channel(s) {', '.join(str(int(b)) for b in bad[:8])} are constant"
        raise AnalysisError(msg)
    out: FloatArray = sd
    return out


@dataclasses.dataclass(frozen=True)
class MoespGram:
    """A record compressed for PO-MOESP/CVA: the Gram matrix of its stacked windows.

    Window k is ``[v_{k-i}, …, v_{k+i-1}]`` of ``v = [u/su, y/sy]`` (channels scaled,
    output means removed), flattened time-major; ``gram = Σ_k w_k w_kᵀ`` over the complete
    windows of the record (d = 2 i (n_in + n_out)), built from lagged products
    (:func:`window_gram`). Adding two records' data stacks their windows.

    Attributes:
        horizon: i (block rows of the past and of the future).
        gram: (d, d).
        n: number of samples.
        su, sy: (n_in,), (n_out,) channel scales.
    """

    horizon: int
    gram: FloatArray
    n: int
    su: FloatArray
    sy: FloatArray

    def __add__(self, other: MoespGram) -> MoespGram:
        if self.horizon != other.horizon or self.gram.shape != other.gram.shape:
            msg = "cannot add MOESP data of different horizon or channel count"
            raise ValueError(msg)
        return MoespGram(self.horizon, self.gram + other.gram, self.n + other.n,
                         self.su, self.sy)

    @property
    def n_in(self) -> int:
        """Number of measured input channels."""
        return int(self.su.shape[0])

    @property
    def n_out(self) -> int:
        """Number of output channels."""
        return int(self.sy.shape[0])


def moesp_gram(y: FloatArray, u: FloatArray, horizon: int, *, su: FloatArray | None = None,
               sy: FloatArray | None = None) -> MoespGram:
    """Compress a record for PO-MOESP/CVA (see :class:`MoespGram`).

    Args:
        y: (n_samples, n_out) outputs; u: (n_samples, n_in) measured inputs.
        horizon: i, past and future block rows (the largest model order is (i − 1) n_out).
        su, sy: channel scales (default: this record's standard deviations); pass the same
            scales for every segment whose data are added.
    """
    if y.ndim != 2 or u.ndim != 2 or y.shape[0] != u.shape[0]:
        msg = f"y {y.shape} and u {u.shape} must be (n_samples, channels) of equal length"
        raise AnalysisError(msg)
    if y.shape[0] <= 4 * horizon:
        msg = f"{y.shape[0]} samples are too few for a MOESP horizon of {horizon}"
        raise AnalysisError(msg)
    su = channel_scales(u, "input") if su is None else su
    sy = channel_scales(y, "output") if sy is None else sy
    v = np.hstack([u / su, (y - y.mean(axis=0)) / sy])
    return MoespGram(horizon, window_gram(v, 2 * horizon), int(v.shape[0]), su, sy)


def window_gram(v: FloatArray, t: int) -> FloatArray:
    """``Σ_k w_k w_kᵀ`` over the complete windows ``w_k = [v_k, …, v_{k+t-1}]`` (time-major).

    The block Toeplitz matrix of the lagged sums (:func:`lag_sums`) is the Gram matrix of
    every window of the zero-padded record; the 2 (t − 1) partial windows at the two ends
    are subtracted explicitly (they would tie a zero past to a non-zero future and bias
    lightly damped modes). Cost: the t lagged sums plus 2t rank-one updates of size d².

    Args:
        v: (n, nv) samples; t: window length (< n).

    Returns:
        (t nv, t nv).
    """
    n, nv = v.shape
    lags = lag_sums(v, t)
    g = np.empty((t, nv, t, nv))
    for a in range(t):
        for b in range(t):
            g[a, :, b, :] = lags[a - b] if a >= b else lags[b - a].T
    pad = np.zeros((3 * t - 2, nv))
    edge = np.zeros((2 * (t - 1), t * nv))
    pad[t - 1:2 * t - 1] = v[:t]  # windows starting at k = −(t−1) … −1
    for j in range(t - 1):
        edge[j] = pad[j:j + t].reshape(-1)
    pad[:] = 0.0
    pad[:t] = v[n - t:]  # windows starting at k = n − t + 1 … n − 1
    for j in range(t - 1):
        edge[t - 1 + j] = pad[j + 1:j + 1 + t].reshape(-1)
    out: FloatArray = g.reshape(t * nv, t * nv) - edge.T @ edge
    return out


def lag_sums(v: FloatArray, n_lags: int, chunk: int = 2048) -> FloatArray:
    """``S[τ] = Σ_k v_{k+τ} v_kᵀ`` over every available pair, τ = 0 … n_lags − 1.

    Args:
        v: (n_samples, nv).
        n_lags: number of lags T (< n_samples).

    Returns:
        (T, nv, nv).
    """
    n, nv = v.shape
    t = n_lags
    out = np.zeros((nv, t, nv))  # out[:, τ, :] = Σ_k v_k v_{k+τ}ᵀ  (transposed below)
    win = sliding_window_view(v, (t, nv))[:, 0]  # (n - t + 1, t, nv)
    for start in range(0, win.shape[0], chunk):
        block = win[start:start + chunk]
        out += np.einsum("ka,kb->ab", block[:, 0, :], block.reshape(block.shape[0], t * nv),
                         optimize=True).reshape(nv, t, nv)
    tail = v[n - t + 1:]  # pairs whose later sample lies beyond the last full window
    for tau in range(t - 1):
        m = tail.shape[0] - tau
        out[:, tau, :] += tail[:m].T @ tail[tau:tau + m]
    res: FloatArray = np.ascontiguousarray(out.transpose(1, 2, 0))
    return res


def moesp(data: MoespGram, orders: Sequence[int], dt: float, *, weighting: str = "moesp",
          ridge: float = 1e-10) -> list[ModalSet]:
    """PO-MOESP / CVA subspace identification: modes of the models of the given orders.

    Covariance form: with the window sums split into future inputs f_u, past p = (u, y) and
    future outputs f_y, and partial sums given the future inputs
    ``Σ_ab|u = Σ_ab − Σ_a,fu Σ_fu,fu⁻¹ Σ_fu,b``, the matrix
    ``M = W Σ_fy,p|u Σ_pp|u^{-½}`` has the column space of the extended observability matrix
    (W = I for PO-MOESP, ``Σ_fy,fy|u^{-½}`` for CVA). ``M = U S Vᵀ``,
    ``Γ = W⁻¹ U_n S_n^{½}``, ``C = Γ[:l]``, ``A = Γ_↑⁺ Γ_↓`` (shift invariance, least
    squares). Consistent with white output noise and unmeasured process noise independent of
    the input (the past is the instrument); the same left factor as PO-MOESP's ``L₃₂``.
    ``ridge`` × the mean diagonal is added to the Gram matrix (a band-limited input, e.g. a
    dither, leaves the input block singular outside its band).
    """
    if weighting not in ("moesp", "cva"):
        msg = f"weighting {weighting!r} is not 'moesp' or 'cva'"
        raise ValueError(msg)
    i, m, l_out = data.horizon, data.n_in, data.n_out
    nv = m + l_out
    d = 2 * i * nv
    idx = np.arange(d).reshape(2 * i, nv)
    fu, fy = idx[i:, :m].ravel(), idx[i:, m:].ravel()
    past = np.concatenate([idx[:i, :m].ravel(), idx[:i, m:].ravel()])
    g = data.gram
    g = g + ridge * np.trace(g) / d * np.eye(d)
    rest = np.concatenate([past, fy])
    g_uu = g[np.ix_(fu, fu)]
    g_ur = g[np.ix_(fu, rest)]
    partial = g[np.ix_(rest, rest)] - g_ur.T @ np.linalg.solve(g_uu, g_ur)
    n_p = past.shape[0]
    s_pp, s_fp, s_ff = partial[:n_p, :n_p], partial[n_p:, :n_p], partial[n_p:, n_p:]
    lp = np.linalg.cholesky(s_pp)
    mm = np.linalg.solve(lp, s_fp.T).T  # Σ_fp Σ_pp^{-½} (lower Cholesky form)
    if weighting == "cva":
        lf = np.linalg.cholesky(s_ff)
        mm = np.linalg.solve(lf, mm)
    ev, u_svd = np.linalg.eigh(mm @ mm.T)  # left singular vectors of mm
    u_svd, sig = u_svd[:, ::-1], np.sqrt(np.clip(ev[::-1], 0.0, None))
    n_max = max(orders)
    if n_max > (i - 1) * l_out:
        msg = f"model order {n_max} exceeds what a horizon of {i} with {l_out} outputs gives"
        raise AnalysisError(msg)
    gam = u_svd[:, :n_max] * np.sqrt(sig[:n_max])[None, :]
    if weighting == "cva":
        gam = lf @ gam
    return shift_invariance(gam, l_out, orders, dt, data.sy)


def shift_invariance(gam: FloatArray, l_out: int, orders: Sequence[int], dt: float,
                     output_scale: FloatArray | None = None) -> list[ModalSet]:
    """Modes from an extended observability matrix for nested orders.

    ``A_n = Γ_↑,n⁺ Γ_↓,n`` for the first n columns of ``gam`` ((rows, n_max)); one QR of
    ``Γ_↑`` serves every order (the QR of leading columns is nested).
    """
    q, r = np.linalg.qr(gam[:-l_out])
    qtg = q.T @ gam[l_out:]
    out = []
    for n in orders:
        a = sla.solve_triangular(r[:n, :n], qtg[:n, :n])
        out.append(modes_of(a, gam[:l_out, :n], dt, n, output_scale))
    return out


def era(markov: FloatArray, orders: Sequence[int], dt: float, rows: int, cols: int,
        output_scale: FloatArray | None = None) -> list[ModalSet]:
    """ERA realizations of the given orders from one SVD of the block Hankel matrix.

    Args:
        markov: (n_lags, n_out, n_ref) ``Y_1, Y_2, …`` (n_lags ≥ rows + cols).
        orders: model orders n (each ≤ min(rows n_out, cols n_ref)).
        dt: sampling period (s).
        rows, cols: block rows and columns of the Hankel matrix.
        output_scale: channel scale applied to the shapes (see :func:`modes_of`).
    """
    n_lags, l_out, n_ref = markov.shape
    if n_lags < rows + cols:
        msg = f"ERA needs {rows + cols} lags, got {n_lags}"
        raise AnalysisError(msg)
    idx = np.arange(rows)[:, None] + np.arange(cols)[None, :]  # (rows, cols) lag - 1
    h0 = markov[idx].transpose(0, 2, 1, 3).reshape(rows * l_out, cols * n_ref)
    h1 = markov[idx + 1].transpose(0, 2, 1, 3).reshape(rows * l_out, cols * n_ref)
    u_svd, sig, vt = np.linalg.svd(h0, full_matrices=False)
    n_max = max(orders)
    if n_max > sig.shape[0]:
        msg = f"model order {n_max} exceeds the Hankel rank bound {sig.shape[0]}"
        raise AnalysisError(msg)
    un, vn, sn = u_svd[:, :n_max], vt[:n_max].T, sig[:n_max]
    core = un.T @ h1 @ vn
    out = []
    for n in orders:
        w = 1.0 / np.sqrt(sn[:n])
        a = w[:, None] * core[:n, :n] * w[None, :]
        c = un[:l_out, :n] * np.sqrt(sn[:n])[None, :]
        out.append(modes_of(a, c, dt, n, output_scale))
    return out


def correlations(y: FloatArray, max_lag: int, refs: Sequence[int] | None = None) -> FloatArray:
    """Output correlations ``R_j = Σ_k y_{k+j} y_ref,kᵀ / (N − j)``, j = 1..max_lag.

    Args:
        y: (n_samples, n_out), mean removed by the caller or here (it is removed).
        max_lag: largest lag.
        refs: reference channel indices (default: all).

    Returns:
        (max_lag, n_out, n_ref).
    """
    n = y.shape[0]
    if n <= 4 * max_lag:
        msg = f"{n} samples are too few for correlations up to lag {max_lag}"
        raise AnalysisError(msg)
    yc = y - y.mean(axis=0)
    ref_idx = list(range(y.shape[1])) if refs is None else list(refs)
    nfft = 1 << int(np.ceil(np.log2(n + max_lag + 1)))
    spec = np.fft.rfft(yc, n=nfft, axis=0)  # (nf, n_out)
    out = np.empty((max_lag, y.shape[1], len(ref_idx)))
    norm = (n - np.arange(1, max_lag + 1)).astype(float)
    for col, r in enumerate(ref_idx):
        cross = np.fft.irfft(spec * np.conj(spec[:, r])[:, None], n=nfft, axis=0)
        out[:, :, col] = cross[1:max_lag + 1] / norm[:, None]
    return out


def lowpass_decimate(y: FloatArray, factor: int, cutoff_hz: float, dt: float,
                     order: int = 8, highpass_hz: float = 0.0) -> FloatArray:
    """Band filtering and decimation of one band: causal Butterworth high-pass (order 4,
    corner ``highpass_hz``; 0: none) and low-pass (``order``, corner ``cutoff_hz``; 0: none),
    then every ``factor``-th sample (anti-alias filtering before decimation).

    The filters are causal (``sosfilt``), so the filtered output is the output of the
    cascade system × filter driven by the same white noise: its correlations keep exactly
    the system's poles (decimated, ``z^factor``, i.e. the same continuous poles) and add the
    filters' own, known, heavily damped poles near their corners (ζ ≥ sin(π / 2·order));
    those lie outside the band of interest and are discarded with the band's frequency
    limits. The high-pass removes the strong low modes from a higher band: the estimation
    error of the correlations scales with the power of the filtered signal.
    """
    from scipy.signal import butter, sosfilt

    nyq = 0.5 / dt
    out: FloatArray = y - y.mean(axis=0)
    if highpass_hz > 0:
        if not highpass_hz < nyq:
            msg = f"high-pass corner {highpass_hz:g} Hz above the Nyquist {nyq:g} Hz"
            raise AnalysisError(msg)
        out = sosfilt(butter(4, highpass_hz / nyq, btype="highpass", output="sos"), out,
                      axis=0)
    if cutoff_hz > 0:
        if not cutoff_hz < nyq:
            msg = f"low-pass corner {cutoff_hz:g} Hz outside (0, {nyq:g}) Hz"
            raise AnalysisError(msg)
        out = sosfilt(butter(order, cutoff_hz / nyq, output="sos"), out, axis=0)
    res: FloatArray = np.ascontiguousarray(out[::max(1, factor)])
    return res


def select_references(corr: FloatArray, n_ref: int) -> list[int]:
    """Reference channels of reference-based SSI-COV by pivoted QR.

    ``corr`` (n_lags, n_out, n_out) all-channel correlations; the dominant left singular
    subspace of ``[R_1 … R_L]`` (rank ``n_ref``) is the space the references must span;
    QR with column pivoting of its transposed basis picks the ``n_ref`` channels that span
    it best (the classic subset selection of Golub & Van Loan, *Matrix Computations*,
    §5.5.7), so that every strongly excited mode is seen by some reference.
    """
    n_lags, n_out, _ = corr.shape
    k = min(n_ref, n_out)
    if k >= n_out:
        return list(range(n_out))
    h = corr.transpose(1, 0, 2).reshape(n_out, n_lags * n_out)
    u_svd = np.linalg.svd(h, full_matrices=False)[0][:, :k]
    piv = sla.qr(u_svd.T, pivoting=True, mode="r")[1]
    return sorted(int(p) for p in piv[:k])
