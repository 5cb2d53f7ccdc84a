"""engine.disc: Gaussian mass of a disc, against an independent mpmath reference.

The reference shares no code or formulation with the implementation: it works in
the ORIGINAL coordinates, in polar coordinates centred on the mean,

    P = 1 / (2 pi sqrt(det S)) * int dt  int_{rho in disc along direction t} rho
        exp(-A(t) rho^2 / 2) drho,                 A(t) = u(t)^T S^-1 u(t),

where the radial integral is closed-form, and integrates over the angle with
mpmath's tanh-sinh quadrature from the exact float inputs, carrying 20 digits
beyond those lost to cancellation (checked: raising that to 31 changes no
reference by more than 2e-18) and to the tiny angle under which a disc much
smaller than |m| is seen from the mean. The implementation works in principal
axes with a chord formula and Gauss-Legendre in double precision (or, for a disc
small next to the standard deviations, a series about the disc's centre).
"""

from __future__ import annotations

import functools
import math

import mpmath as mp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import find_peaks

from occrisk_service.engine import disc
from occrisk_service.engine.disc import log_p_disc, p_disc
from occrisk_service.engine.errors import InvalidInputError

DPS = 20  # digits kept after the cancellation in S^-1 (ref_p adds log10 cond(S))
RTOL = 1e-9  # the accuracy requirement


# --------------------------------------------------------------------------
# Independent reference (mpmath)
# --------------------------------------------------------------------------


def _breakpoints(log_f, lo: float, hi: float, n: int = 20001) -> tuple[list[float], float]:
    """Split [lo, hi] for tanh-sinh: geometric points around each peak of log_f.

    Located on a float grid (approximate on purpose: the points only guide the
    quadrature; mpmath's own error estimate is checked).
    """
    x = np.linspace(lo, hi, n)
    with np.errstate(all="ignore"):
        y = log_f(x)
    y = np.where(np.isfinite(y), y, -1e300)
    top = float(y.max())
    peaks = [i for i in find_peaks(y, prominence=1.0)[0] if y[i] > top - 80]
    peaks = sorted({*peaks, int(np.argmax(y))})
    sig = np.flatnonzero(y > top - 80)
    s_lo, s_hi = x[max(sig[0] - 1, 0)], x[min(sig[-1] + 1, n - 1)]
    pts = {lo, hi, float(s_lo), float(s_hi)}
    step = (hi - lo) / (n - 1)
    for i in peaks:
        pts.add(float(x[i]))
        h = step / 4
        while h < s_hi - s_lo:
            pts.update(q for q in (x[i] - h, x[i] + h) if s_lo < q < s_hi)
            h *= 8
    if len(pts) < 6:
        pts.update(np.linspace(s_lo, s_hi, 5).tolist())
    return sorted(pts), top


def ref_p(mean, cov, radius) -> mp.mpf:
    """P(|r| <= radius), r ~ N(mean, cov) with cov non-singular, as an mpf."""
    mf = [float(v) for v in np.asarray(mean).ravel()]
    sf = np.asarray(cov, dtype=float)
    af, bf, df, rf = float(sf[0, 0]), float(sf[0, 1]), float(sf[1, 1]), float(radius)
    # Working precision: DPS digits plus those lost to cancellation in S^-1 and A(t)
    # (log10 cond S) and in R^2 - |m|^2 (exact here: squares of doubles need 107 bits).
    lam = np.linalg.eigvalsh(sf)
    with mp.workdps(60):
        gap_exact = abs(mp.mpf(rf) ** 2 - mp.mpf(mf[0]) ** 2 - mp.mpf(mf[1]) ** 2)
        lost_gap = max(0, int(mp.ceil(mp.log10(rf * rf / max(gap_exact, mp.mpf(10) ** -40)))))
    # A disc far smaller than |m| is seen from the mean under an angle ~R / |m|: the
    # angles base + psi below lose log10(|m| / R) digits.
    lost_angle = max(0, math.ceil(math.log10(math.hypot(*mf) / rf))) if any(mf) else 0
    dps = DPS + math.ceil(math.log10(lam[1] / max(lam[0], lam[1] * 1e-30))) + lost_gap
    dps += lost_angle
    with mp.workdps(dps):
        m0, m1, a, b, d, r = (mp.mpf(v) for v in (*mf, af, bf, df, rf))
        det = a * d - b * b
        assert det > 0, "reference needs a non-singular covariance"
        ia, ib, id_ = d / det, -b / det, a / det
        mm = m0 * m0 + m1 * m1
        gap = r * r - mm
        # float copies, only to place breakpoints
        detf = af * df - bf * bf
        iaf, ibf, idf = df / detf, -bf / detf, af / detf
        mmf = mf[0] ** 2 + mf[1] ** 2

        def quad_form(c, s):
            return ia * c * c + 2 * ib * c * s + id_ * s * s

        if gap > 0:  # mean inside: every ray leaves the disc once, at rho_out
            lo, hi = mp.mpf(0), 2 * mp.pi

            def f(t):
                c, s = mp.cos(t), mp.sin(t)
                big_a = quad_form(c, s)
                mu = m0 * c + m1 * s
                sq = mp.sqrt(mu * mu + gap)
                rho = gap / (mu + sq) if mu > 0 else sq - mu
                return -mp.expm1(-big_a * rho * rho / 2) / big_a

            def log_f(t):
                c, s = np.cos(t), np.sin(t)
                big_a = iaf * c * c + 2 * ibf * c * s + idf * s * s
                mu = mf[0] * c + mf[1] * s
                rho = -mu + np.sqrt(mu * mu + rf * rf - mmf)
                return np.log(-np.expm1(-big_a * rho * rho / 2)) - np.log(big_a)

        else:  # mean outside: rays within asin(R/|m|) of the origin cross [rho1, rho2]
            nm = mp.sqrt(mm)
            base = mp.atan2(-m1, -m0)
            half = mp.asin(r / nm) if r < nm else mp.pi / 2
            lo, hi = -half, half

            def f(psi):
                c, s = mp.cos(base + psi), mp.sin(base + psi)
                disc2 = r * r - mm * mp.sin(psi) ** 2
                if disc2 <= 0:
                    return mp.mpf(0)
                sq, cp = mp.sqrt(disc2), nm * mp.cos(psi)
                rho1 = -gap / (cp + sq)  # rho2^2 - rho1^2 = 4 cp sq
                big_a = quad_form(c, s)
                return mp.exp(-big_a * rho1 * rho1 / 2) * -mp.expm1(-2 * big_a * cp * sq) / big_a

            basef, nmf = math.atan2(-mf[1], -mf[0]), math.sqrt(mmf)

            def log_f(psi):
                c, s = np.cos(basef + psi), np.sin(basef + psi)
                big_a = iaf * c * c + 2 * ibf * c * s + idf * s * s
                sq = np.sqrt(np.maximum(rf * rf - mmf * np.sin(psi) ** 2, 0.0))
                cp = nmf * np.cos(psi)
                rho1 = (mmf - rf * rf) / (cp + sq)
                return (
                    -big_a * rho1**2 / 2 + np.log(-np.expm1(-2 * big_a * cp * sq)) - np.log(big_a)
                )

        pts, top = _breakpoints(log_f, float(lo), float(hi))
        pts[0], pts[-1] = lo, hi
        scale = mp.exp(-mp.mpf(top))  # mp.quad's tolerance is absolute: work near 1
        val, err = mp.quad(lambda t: f(t) * scale, pts, error=True)
        assert err <= mp.mpf(10) ** (-16) * val, "reference quadrature did not converge"
        return val / scale / (2 * mp.pi * mp.sqrt(det))


def ref_rank1(mean, v, radius) -> mp.mpf:
    """P(|mean + z v| <= radius), z ~ N(0, 1): a 1-D normal CDF difference."""
    with mp.workdps(DPS + 20):
        m0, m1, v0, v1, r = (mp.mpf(float(x)) for x in (*mean, *v, radius))
        vv, mv, mm = v0 * v0 + v1 * v1, m0 * v0 + m1 * v1, m0 * m0 + m1 * m1
        disc2 = mv * mv - vv * (mm - r * r)
        if disc2 <= 0:
            return mp.mpf(0)
        z1, z2 = (-mv - mp.sqrt(disc2)) / vv, (-mv + mp.sqrt(disc2)) / vv
        if z1 > 0:
            return mp.ncdf(-z1) - mp.ncdf(-z2)
        if z2 < 0:
            return mp.ncdf(z2) - mp.ncdf(z1)
        return 1 - mp.ncdf(z1) - mp.ncdf(-z2)


def rel_err_log(log_p: float, ref: mp.mpf) -> float:
    """|P / ref - 1| computed from log P (valid far below float underflow)."""
    with mp.workdps(DPS):
        return float(abs(mp.expm1(mp.mpf(log_p) - mp.log(ref))))


def rot(deg: float) -> np.ndarray:
    t = math.radians(deg)
    return np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])


def cov_of(sx: float, sy: float, deg: float) -> np.ndarray:
    """Covariance with standard deviations sx, sy along axes rotated by deg (float)."""
    r = rot(deg)
    return r @ np.diag([sx**2, sy**2]) @ r.T


def _toward(deg: float, cov: np.ndarray, k: float, radius: float = 1.0) -> np.ndarray:
    """Mean in direction deg, k Mahalanobis units outside the disc along that ray."""
    u = np.array([math.cos(math.radians(deg)), math.sin(math.radians(deg))])
    return u * (radius + k / math.sqrt(u @ np.linalg.inv(cov) @ u))


# --------------------------------------------------------------------------
# Cases: (mean, cov, radius, (lo, hi) decade bracket of P or None)
# --------------------------------------------------------------------------

_ANISO = cov_of(0.15, 0.05, 75.0)
_ELONG = cov_of(1.0, 1e-4, 30.0)  # 1e4:1 in sigma, rotated 30 degrees
_ELONG_WIDE = cov_of(100.0, 1e-2, 30.0)
_TINY = cov_of(1e-6, 1e-6, 0.0)
_HUGE = cov_of(1e4, 1e4, 0.0)


def _random_cases(n: int, seed: int) -> dict[str, tuple]:
    rng = np.random.default_rng(seed)
    out = {}
    for i in range(n):
        radius = float(10 ** rng.uniform(-1, 1))
        sx = radius * 10 ** rng.uniform(-3, 2)
        cov = cov_of(sx, sx / 10 ** rng.uniform(0, 3), rng.uniform(0, 180))
        deg = rng.uniform(0, 360)
        if i % 3 == 0:  # inside or near the boundary
            u = np.array([math.cos(math.radians(deg)), math.sin(math.radians(deg))])
            mean = u * radius * rng.uniform(0, 1.0)
        else:  # outside, down to ~1e-250
            mean = _toward(deg, cov, rng.uniform(0, 33), radius)
        out[f"random{i}"] = (mean, cov, radius, None)
    return out


CASES: dict[str, tuple] = {
    **_random_cases(10, seed=20240611),
    # tiny sigma next to a unit radius: P ~ 1, 1/2, and a 1e-250 tail
    "tiny_inside": (np.array([0.3, 0.2]), _TINY, 1.0, (1.0, 1.0)),
    "tiny_on_edge": (np.array([0.6, 0.8]), _TINY, 1.0, (0.4, 0.6)),
    "tiny_tail_1e-250": (np.array([0.28, 0.96]) * (1 + 33.6e-6), _TINY, 1.0, (1e-255, 1e-245)),
    "tiny_aniso_tail": (
        _toward(115.0, cov_of(3e-6, 1e-6, 20.0), 25.0),
        cov_of(3e-6, 1e-6, 20.0),
        1.0,
        (1e-160, 1e-120),
    ),
    # huge sigma, small radius
    "huge_centred": (np.array([0.0, 0.0]), _HUGE, 0.1, (1e-11, 1e-10)),
    "huge_offset": (np.array([3e3, -2e4]), _HUGE, 0.1, (1e-12, 1e-11)),
    "huge_aniso": (np.array([3e3, -2e4]), cov_of(3e4, 1e4, 40.0), 0.1, (1e-12, 1e-11)),
    "huge_tail_1e-27": (np.array([8.5e4, 2e4]), _HUGE, 0.1, None),
    # ... the normal mass of a tiny chord (2c/sigma ~ 1e-7) deep in a tail, and a mean
    # so far (1e11 R) that the ends of the chord are not resolvable in y
    "huge_tiny_chord_tail": (
        _toward(51.6, _HUGE * 100, 30.5, 0.01),
        _HUGE * 100,
        0.01,
        (1e-220, 1e-210),
    ),
    "huge_far_offset": (np.array([3e9, -2e9]), cov_of(3e9, 1e9, 40.0), 0.01, (1e-27, 1e-25)),
    # sigma = 1e-8 R with the mean off the axes: c - |mu| must be formed without
    # cancellation (c and mu both ~R, their gap ~30 sigma)
    "tinier_diag_tail": (np.array([0.6, 0.8]) * (1 + 30.1e-8), _TINY * 1e-4, 1.0, (1e-205, 1e-195)),
    "tinier_aniso_tail": (
        np.array([0.6, 0.8]) * (1 + 30.1e-8),
        cov_of(2e-8, 1e-8, 70.0),
        1.0,
        (1e-60, 1e-50),
    ),
    # 1e6:1 and 1e7:1, offsets along both axes: the rounding-level correlation left
    # by a float rotation (about 1e-16 * s_x / s_y) has to be carried
    "elong_1e6_tail": (
        rot(30.0) @ [15.0, 1 + 20e-6],
        cov_of(1.0, 1e-6, 30.0),
        1.0,
        (1e-145, 1e-139),
    ),
    "elong_1e7_tail": (
        rot(30.0) @ [15.0, 1 + 2e-6],
        cov_of(1.0, 1e-7, 30.0),
        1.0,
        (1e-145, 1e-139),
    ),
    # elongated 1e4:1 rotated 30 degrees
    "elong_inside": (np.array([0.2, -0.1]), _ELONG, 1.0, (0.5, 0.8)),
    "elong_wide_inside": (np.array([0.2, -0.1]), _ELONG_WIDE, 1.0, (1e-3, 1e-2)),
    "elong_beside_minor": (rot(30.0) @ [0.0, 1.001], _ELONG, 1.0, (1e-27, 1e-25)),
    "elong_beside_major": (rot(30.0) @ [5.0, 0.0], _ELONG, 1.0, (1e-5, 1e-4)),
    "elong_tail_1e-20": (rot(30.0) @ [0.0, 1.0009], _ELONG, 1.0, (1e-23, 1e-21)),
    "elong_tail_1e-200": (rot(30.0) @ [0.3, 1.00302], _ELONG, 1.0, (1e-205, 1e-200)),
    "elong_tail_1e-250": (rot(30.0) @ [0.2, 1.00335], _ELONG, 1.0, (1e-250, 1e-247)),
    "elong_major_tail_1e-250": (
        rot(30.0) @ [1.0 + 33.5e2, 0.0],
        _ELONG_WIDE,
        1.0,
        (1e-250, 1e-240),
    ),
    # mean deep inside: P near 1
    "deep_inside": (np.array([0.2, 0.1]), cov_of(0.1, 0.05, 10.0), 1.0, (1 - 1e-12, 1.0)),
    "deep_inside_iso": (np.array([0.05, 0.0]), cov_of(0.15, 0.15, 0.0), 1.0, (1 - 1e-8, 1.0)),
    "deep_inside_elong": (np.array([0.01, 0.02]), cov_of(0.1, 1e-5, 30.0), 1.0, (1 - 1e-15, 1.0)),
    # far tails at several covariance shapes
    "iso_tail_1e-20": (_toward(40.0, cov_of(0.1, 0.1, 0), 9.3), cov_of(0.1, 0.1, 0), 1.0, None),
    "iso_tail_1e-100": (_toward(40.0, cov_of(0.1, 0.1, 0), 21.2), cov_of(0.1, 0.1, 0), 1.0, None),
    "iso_tail_1e-200": (_toward(40.0, cov_of(0.1, 0.1, 0), 30.1), cov_of(0.1, 0.1, 0), 1.0, None),
    "iso_tail_1e-250": (_toward(40.0, cov_of(0.1, 0.1, 0), 33.7), cov_of(0.1, 0.1, 0), 1.0, None),
    "aniso_tail_1e-20": (_toward(140.0, _ANISO, 10.3), _ANISO, 1.0, None),
    "aniso_tail_1e-100": (_toward(140.0, _ANISO, 22.5), _ANISO, 1.0, None),
    "aniso_tail_1e-200": (_toward(140.0, _ANISO, 31.5), _ANISO, 1.0, None),
    "aniso_tail_1e-250": (_toward(140.0, _ANISO, 35.1), _ANISO, 1.0, None),
}
# Sigma ratios past 1e10 (eigenvalue ratio 1e-22) are still full rank: the minor axis is
# not negligible next to the radius, so treating it as a line would give 0.
CASES["ratio_1e11_minor_beside_disc"] = (
    np.array([0.0, 10.0]),
    np.diag([1e24, 100.0]),
    1.0,
    (1e-15, 1e-13),
)
CASES["ratio_1e11_minor_inside"] = (np.array([3.0, 0.2]), np.diag([1e14, 1e-8]), 1.0, None)

# Tail cases named "..._1e-K" without a band must land within 3 decades of 1e-K.
for _name, (_m, _c, _r, _band) in list(CASES.items()):
    if _band is None and "_1e-" in _name:
        _k = int(_name.rsplit("_1e-", 1)[1])
        CASES[_name] = (_m, _c, _r, (10.0 ** (-_k - 3), 10.0 ** (-_k + 3)))


@functools.cache
def reference(name: str) -> mp.mpf:
    mean, cov, radius, _ = CASES[name]
    return ref_p(mean, cov, radius)


@pytest.mark.parametrize("name", list(CASES))
def test_against_mpmath(name):
    mean, cov, radius, band = CASES[name]
    ref = reference(name)
    if band is not None:  # the case is the regime its name claims
        assert band[0] <= ref <= band[1], f"reference {mp.nstr(ref, 5)} outside {band}"
    log_p = log_p_disc(mean[None], cov[None], radius)[0]
    assert rel_err_log(log_p, ref) <= RTOL
    p = p_disc(mean[None], cov[None], radius)[0]  # the float result itself
    assert abs(p - float(ref)) <= RTOL * float(ref)
    assert 0.0 < p <= 1.0


def test_adaptive_fallback_is_accurate(monkeypatch):
    """Force every entry through the scipy.integrate.quad fallback."""
    names = ["elong_inside", "tiny_on_edge", "huge_aniso", "aniso_tail_1e-200", "random1"]
    monkeypatch.setattr(disc, "_CONVERGED_RTOL", -1.0)  # never accept Gauss-Legendre
    for name in names:
        mean, cov, radius, _ = CASES[name]
        log_p = log_p_disc(mean[None], cov[None], radius)[0]
        assert rel_err_log(log_p, reference(name)) <= RTOL, name


def test_batch_mixes_paths_consistently():
    """One call with zero, rank-1 and regular covariances equals separate calls."""
    names = list(CASES)[:12]
    means = [CASES[n][0] for n in names] + [np.array([0.5, 0.0]), np.array([0.3, 0.2])]
    covs = [CASES[n][1] for n in names] + [np.zeros((2, 2)), np.array([[1.0, 1.0], [1.0, 1.0]])]
    radii = [CASES[n][2] for n in names] + [1.0, 0.7]
    batch = log_p_disc(np.array(means), np.array(covs), np.array(radii))
    single = [
        log_p_disc(m[None], c[None], r)[0] for m, c, r in zip(means, covs, radii, strict=True)
    ]
    np.testing.assert_array_equal(np.isfinite(batch), np.isfinite(single))
    finite = np.isfinite(batch)
    assert np.all(np.abs(np.expm1(batch[finite] - np.array(single)[finite])) <= 1e-13)


def _heterogeneous_rows(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` rows mixing every path: quadrature in y and in psi, small discs, rank one,
    zero covariance, far tails and screened entries, over many scales."""
    rng = np.random.default_rng(seed)
    means, covs, radii = [], [], []
    kinds = ["inside", "tail", "tail", "small", "rank1", "zero", "far", "elongated"]
    for i in range(n):
        kind = kinds[i % len(kinds)]
        radius = float(10 ** rng.uniform(-2, 2))
        deg, phi = rng.uniform(0, 180), rng.uniform(0, 2 * math.pi)
        u = np.array([math.cos(phi), math.sin(phi)])
        if kind == "small":  # R / sigma from 1e-15 to 1e-3
            sy = radius * 10 ** rng.uniform(3, 15)
            cov = cov_of(sy * 10 ** rng.uniform(0, 2), sy, deg)
            mean = u * sy * rng.uniform(0, 4)
        elif kind == "rank1":
            cov = cov_of(radius * 10 ** rng.uniform(-3, 1), 0.0, deg)
            mean = u * radius * rng.uniform(0, 3)
        elif kind == "zero":
            cov, mean = np.zeros((2, 2)), u * radius * rng.uniform(0, 2)
        else:
            sx = radius * 10 ** rng.uniform(-4, 2)
            ratio = 10 ** rng.uniform(4, 7) if kind == "elongated" else 10 ** rng.uniform(0, 3)
            cov = cov_of(sx, sx / ratio, deg)
            if kind == "inside":
                mean = u * radius * rng.uniform(0, 1.2)
            else:  # Mahalanobis distance beyond the disc: P from ~1 to 1e-250, or screened
                k = rng.uniform(1500, 3000) if kind == "far" else rng.uniform(0, 33)
                mean = _toward(math.degrees(phi), cov, k, radius)
        means.append(mean)
        covs.append(cov)
        radii.append(radius)
    return np.array(means), np.array(covs), np.array(radii)


def test_batch_equals_row_by_row():
    """Many heterogeneous rows in one call give each row's own result: the vectorized
    steps (searches, quadrature blocks, retries on a subset) never couple rows."""
    means, covs, radii = _heterogeneous_rows(160, seed=11)
    batch = log_p_disc(means, covs, radii)
    single = np.array(
        [log_p_disc(m[None], c[None], r)[0] for m, c, r in zip(means, covs, radii, strict=True)]
    )
    np.testing.assert_array_equal(np.isfinite(batch), np.isfinite(single))
    finite = np.isfinite(batch)
    assert finite.sum() > 120  # the far rows are screened to -inf, the rest are not
    assert np.all(np.abs(np.expm1(batch[finite] - single[finite])) <= 1e-12)
    # Reordered and duplicated within one call: still each row's own result.
    order = np.concatenate([np.arange(160)[::-1], np.arange(0, 160, 3)])
    again = log_p_disc(means[order], covs[order], radii[order])
    np.testing.assert_array_equal(np.isfinite(again), np.isfinite(single[order]))
    fin = np.isfinite(again)
    assert np.all(np.abs(np.expm1(again[fin] - single[order][fin])) <= 1e-12)


def test_kronrod_rule_is_exact():
    """The embedded rules: Kronrod exact to degree 47, its Gauss part the 15-point rule."""
    x, w = disc._GK_X, disc._GK_W
    assert x.shape == (31,) and np.all(np.diff(x) > 0)
    for k in range(48):
        exact = 2.0 / (k + 1) if k % 2 == 0 else 0.0
        assert abs(w[:, 0] @ x**k - exact) <= 1e-15, k
    gauss = w[:, 0] - w[:, 1]
    nodes, weights = np.polynomial.legendre.leggauss(15)
    np.testing.assert_allclose(x[gauss != 0.0], nodes, rtol=0, atol=1e-15)
    np.testing.assert_allclose(gauss[gauss != 0.0], weights, rtol=0, atol=1e-14)


def test_far_below_underflow_log_is_accurate():
    mean, cov = _toward(140.0, _ANISO, 120.0), _ANISO  # P ~ 1e-3057
    ref = ref_p(mean, cov, 1.0)
    assert ref < mp.mpf(10) ** -2000
    log_p = log_p_disc(mean[None], cov[None], 1.0)[0]
    with mp.workdps(DPS):
        assert abs(log_p - float(mp.log(ref))) <= 1e-12 * abs(log_p)
    assert p_disc(mean[None], cov[None], 1.0)[0] == 0.0  # underflows, as a float must


# --------------------------------------------------------------------------
# Discs small next to sigma (R / sigma down to 1e-17)
# --------------------------------------------------------------------------


def _mahalanobis_mean(cov: np.ndarray, deg: float, k: float) -> np.ndarray:
    """Mean at Mahalanobis distance k from the origin, in direction deg."""
    u = np.array([math.cos(math.radians(deg)), math.sin(math.radians(deg))])
    return u * (k / math.sqrt(u @ np.linalg.inv(cov) @ u))


_SMALL_SHAPES = {
    # (covariance, mean), both in units of the smaller standard deviation
    "iso_centred": (cov_of(1.0, 1.0, 0.0), np.zeros(2)),
    "aniso_centred": (cov_of(3.0, 1.0, 25.0), np.zeros(2)),
    "aniso_offset": (cov_of(3.0, 1.0, 25.0), np.array([1.3, -0.7])),
    "aniso_tail": (cov_of(3.0, 1.0, 25.0), _mahalanobis_mean(cov_of(3.0, 1.0, 25.0), 70.0, 25.0)),
    "elong_offset": (cov_of(1e3, 1.0, 60.0), _mahalanobis_mean(cov_of(1e3, 1.0, 60.0), 10.0, 3.0)),
    "elong_tail": (cov_of(1e3, 1.0, 60.0), _mahalanobis_mean(cov_of(1e3, 1.0, 60.0), 100.0, 30.0)),
}
_SMALL_RATIOS = [1e-3, 1e-5, 1e-8, 1e-12, 1e-15, 1e-16, 1e-17]  # R / smaller sigma
SMALL_CASES: dict[str, tuple] = {
    f"{shape}_R{ratio:.0e}": (mean, cov, ratio)
    for shape, (cov, mean) in _SMALL_SHAPES.items()
    for ratio in _SMALL_RATIOS
}
# Only the major standard deviation is huge next to R (1e10 R; the minor one is 100 R,
# so these go through the quadrature, with the mean up to 2e11 R away).
for _deg, _k in [(30.0, 2.0), (80.0, 5.0), (-40.0, 20.0)]:
    _t = math.radians(_deg)
    SMALL_CASES[f"major_only_{_deg:g}"] = (
        np.array([_k * 1e10 * math.cos(_t), _k * 100.0 * math.sin(_t)]),
        np.diag([1e20, 1e4]),
        1.0,
    )


@functools.cache
def small_reference(name: str) -> mp.mpf:
    mean, cov, radius = SMALL_CASES[name]
    return ref_p(mean, cov, radius)


@pytest.mark.parametrize("name", list(SMALL_CASES))
def test_small_disc_against_mpmath(name):
    mean, cov, radius = SMALL_CASES[name]
    ref = small_reference(name)
    assert mp.mpf(10) ** -250 < ref < 1
    log_p = log_p_disc(mean[None], cov[None], radius)[0]
    assert rel_err_log(log_p, ref) <= RTOL
    p = p_disc(mean[None], cov[None], radius)[0]
    assert abs(p - float(ref)) <= RTOL * float(ref)


def test_small_disc_batch_all_in_regime():
    """A batch in which every entry has R / sigma <= 1e-3 (none left for quadrature)."""
    names = [n for n in SMALL_CASES if not n.startswith("major_only")]
    mean = np.array([SMALL_CASES[n][0] for n in names])
    cov = np.array([SMALL_CASES[n][1] for n in names])
    radius = np.array([SMALL_CASES[n][2] for n in names])
    log_p = log_p_disc(mean, cov, radius)
    for name, lp in zip(names, log_p, strict=True):
        assert rel_err_log(lp, small_reference(name)) <= RTOL, name


def test_small_disc_far_tail_does_not_fail():
    """Every entry underflows to 0 as a float; the logarithm stays accurate."""
    mean, cov = np.array([[40.0, 0.0]]), np.array([np.diag([1.0, 2.0])])
    assert p_disc(mean, cov, 1e-15)[0] == 0.0  # P ~ 1e-378
    ref = ref_p(mean[0], cov[0], 1e-15)
    log_p = log_p_disc(mean, cov, 1e-15)[0]
    with mp.workdps(DPS):
        assert abs(log_p - float(mp.log(ref))) <= 1e-12 * abs(log_p)


def test_small_disc_mixed_batch():
    """Tiny discs next to regular, zero and rank-one entries: nothing comes back as 0."""
    cov2 = np.diag([1.0, 2.0])
    means = [np.array([1.0, 0.0]), np.zeros(2), CASES["elong_inside"][0], np.array([0.5, 0.0])]
    means += [np.array([0.3, 0.2]), np.array([40.0, 0.0])]
    covs = [cov2, cov2, CASES["elong_inside"][1], np.zeros((2, 2)), np.outer([1.0, 1.0], [1, 1])]
    covs += [cov2]
    radii = [1e-16, 1e-16, 1.0, 1.0, 0.7, 1e-15]
    batch = log_p_disc(np.array(means), np.array(covs), np.array(radii))
    single = [
        log_p_disc(m[None], c[None], r)[0] for m, c, r in zip(means, covs, radii, strict=True)
    ]
    assert np.all(np.isfinite(batch))
    assert np.all(np.abs(np.expm1(batch - np.array(single))) <= 1e-13)
    for i in (0, 1, 2):
        assert rel_err_log(batch[i], ref_p(means[i], covs[i], radii[i])) <= RTOL
    p = p_disc(np.array(means[:2]), np.array(covs[:2]), 1e-16)
    assert p[0] > 1e-33  # was exactly 0 (true value 2.1e-33, checked above)
    assert abs(p[1] / (1e-32 / (2.0 * math.sqrt(2.0))) - 1.0) < 1e-9  # pi R^2 N(0; 0, S)


def test_small_disc_expansion_agrees_with_quadrature(monkeypatch):
    """Below the switch (R / sigma 1e-6 .. 1e-3) both methods agree (measured: 3e-13)."""
    rng = np.random.default_rng(7)
    n = 300
    radius = 10 ** rng.uniform(-6.0, -2.7, n)
    sx = 10 ** rng.uniform(0.0, 2.0, n)
    sy = np.maximum(sx / 10 ** rng.uniform(0.0, 3.0, n), 1.0)
    cov = np.array(
        [cov_of(a, b, d) for a, b, d in zip(sx, sy, rng.uniform(0, 180, n), strict=True)]
    )
    mean = np.array(
        [
            _mahalanobis_mean(c, d, k)
            for c, d, k in zip(cov, rng.uniform(0, 360, n), rng.uniform(0, 30, n), strict=True)
        ]
    )
    expansion = log_p_disc(mean, cov, radius)
    monkeypatch.setattr(disc, "_SMALL_TRACE", 0.0)  # quadrature for everything
    quadrature = log_p_disc(mean, cov, radius)
    assert np.all(np.isfinite(expansion))
    assert np.max(np.abs(np.expm1(expansion - quadrature))) <= 1e-11


# --------------------------------------------------------------------------
# Closed forms and singular covariances
# --------------------------------------------------------------------------


@pytest.mark.parametrize("sigma", [1e-6, 1e-2, 0.3, 1.0, 7.0, 1e4])
@pytest.mark.parametrize("radius", [0.1, 1.0])
def test_isotropic_centred_closed_form(sigma, radius):
    p = p_disc(np.zeros((1, 2)), [sigma**2 * np.eye(2)], radius)[0]
    exact = -np.expm1(-(radius**2) / (2 * sigma**2))  # 1 - exp(-R^2 / (2 sigma^2))
    assert abs(p - exact) <= RTOL * exact


def test_zero_covariance_is_indicator():
    means = np.array([[0.0, 0.0], [0.5, -0.5], [3.0, 4.0], [3.0, 4.000001], [-6.0, 0.0]])
    p = p_disc(means, np.zeros((5, 2, 2)), 5.0)
    np.testing.assert_array_equal(p, [1.0, 1.0, 1.0, 0.0, 0.0])  # |m| = R counts as inside
    assert log_p_disc(means, np.zeros((5, 2, 2)), 5.0)[3] == -np.inf


# Rank-1 covariances v v^T. Integer directions scaled by powers of two are exactly
# singular in floats; the 30-degree one is singular only up to rounding.
_RANK1 = {
    "axis_x": ((0.3, 0.5), (2.0, 0.0), 1.0),
    "axis_y": ((0.3, 0.5), (0.0, 0.25), 1.0),
    "dir_3_4": ((0.2, -0.4), (0.75, 1.0), 1.0),
    "dir_1_-2_near_one": ((0.1, 0.05), (0.01, -0.02), 1.0),
    "dir_5_12_tail": ((8.1, 19.15), (0.3125, 0.75), 1.0),
    "dir_-7_24_far_tail": ((26.05, -89.9), (-0.875, 3.0), 1.0),
    "rounded_30deg": ((1.5, 0.3), (math.cos(math.pi / 6) * 0.4, math.sin(math.pi / 6) * 0.4), 1.0),
    "rounded_30deg_tail": (
        (12.0 * math.cos(math.pi / 6) + 0.2, 12.0 * math.sin(math.pi / 6) - 0.3),
        (math.cos(math.pi / 6) * 0.4, math.sin(math.pi / 6) * 0.4),
        1.0,
    ),
}


@pytest.mark.parametrize("name", list(_RANK1))
def test_rank_one_is_cdf_difference(name):
    mean, v, radius = _RANK1[name]
    cov = np.outer(v, v)
    ref = ref_rank1(mean, v, radius)
    assert ref > 0
    log_p = log_p_disc(np.array([mean]), cov[None], radius)[0]
    assert rel_err_log(log_p, ref) <= RTOL


def test_rank_one_support_missing_disc_is_zero():
    # the line {(x, 1.5)} never meets the unit disc
    p = p_disc([[0.0, 1.5]], [[[4.0, 0.0], [0.0, 0.0]]], 1.0)
    assert p[0] == 0.0


def test_tiny_negative_eigenvalue_is_zero():
    cov = np.array([[1.0, 0.5], [0.5, 0.25 - 1e-16]])  # det = -1.1e-16: rounding only
    p = p_disc([[0.1, 0.2]], [cov], 1.0)[0]
    exact = ref_rank1((0.1, 0.2), (1.0, 0.5), 1.0)
    assert abs(p - float(exact)) <= RTOL * float(exact)


# --------------------------------------------------------------------------
# Properties (hypothesis)
# --------------------------------------------------------------------------


@st.composite
def gaussians(draw, well_conditioned: bool = False):
    """(mean, cov, radius). well_conditioned: sigma >= 1e-3 R, ratio <= 30, mean <= 7 sigma out.

    The rigid-motion test needs the latter: rotating the inputs in floating point
    perturbs them by an ulp, which changes P by ~ eps * (R / sigma) * z + eps *
    (sigma_x / sigma_y)^2 * z^2 relative -- far below 1e-9 only in that regime.
    Both kinds include discs far smaller than sigma (R / sigma from 1e-3 to 1e-18),
    with the mean within a few standard deviations.
    """
    radius = draw(st.floats(0.1, 10.0))
    if well_conditioned:
        sy = radius * 10 ** draw(st.one_of(st.floats(-3.0, 1.0), st.floats(3.0, 18.0)))
        sx = sy * draw(st.floats(1.0, 30.0))
        dist = draw(st.floats(0.0, 1.0)) * (radius + 7.0 * sy)
    else:
        kind = draw(st.sampled_from(["full", "full", "full", "rank1", "zero", "small"]))
        if kind == "small":  # R / sigma_min in [1e-18, 1e-3], mean up to 5 sigma_min out
            sy = radius * 10 ** draw(st.floats(3.0, 18.0))
            sx = sy * 10 ** draw(st.floats(0.0, 3.0))
            dist = draw(st.floats(0.0, 5.0)) * sy
        else:
            sx = radius * 10 ** draw(st.floats(-6.0, 4.0))
            sy = {"full": sx / 10 ** draw(st.floats(0.0, 4.0)), "rank1": 0.0, "zero": 0.0}[kind]
            sx = 0.0 if kind == "zero" else sx
            dist = draw(st.floats(0.0, 3.0)) * radius
    cov = cov_of(sx, sy, draw(st.floats(0.0, 180.0)))
    phi = draw(st.floats(0.0, 2 * math.pi))
    return np.array([math.cos(phi), math.sin(phi)]) * dist, cov, radius


@settings(max_examples=150, deadline=None)
@given(gaussians())
def test_probability_in_unit_interval(g):
    mean, cov, radius = g
    p = p_disc(mean[None], cov[None], radius)[0]
    assert 0.0 <= p <= 1.0


@settings(max_examples=100, deadline=None)
@given(gaussians(well_conditioned=True), st.floats(0.0, 360.0))
def test_rigid_rotation_invariance(g, deg):
    mean, cov, radius = g
    r = rot(deg)
    p = log_p_disc(np.stack([mean, r @ mean]), np.stack([cov, r @ cov @ r.T]), radius)
    assert abs(math.expm1(p[1] - p[0])) <= RTOL


@settings(max_examples=100, deadline=None)
@given(gaussians())
def test_point_symmetry(g):
    mean, cov, radius = g
    p = p_disc(np.stack([mean, -mean]), np.stack([cov, cov]), radius)
    assert abs(p[1] - p[0]) <= 1e-12 * p[0]


@settings(max_examples=100, deadline=None)
@given(gaussians(), st.floats(1.0, 3.0))
def test_monotone_in_radius(g, factor):
    mean, cov, radius = g
    p = p_disc(np.stack([mean, mean]), np.stack([cov, cov]), [radius, radius * factor])
    assert p[0] <= p[1] * (1.0 + RTOL)


# --------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------

_OK_MEAN, _OK_COV = np.zeros((2, 2)), np.stack([np.eye(2), np.eye(2)])


@pytest.mark.parametrize(
    ("mean", "cov", "radius", "message"),
    [
        (np.zeros(3), np.eye(2)[None], 1.0, r"mean must have shape \(N, 2\), got \(3,\)"),
        (np.zeros((2, 3)), _OK_COV, 1.0, r"mean must have shape \(N, 2\), got \(2, 3\)"),
        (_OK_MEAN, np.eye(2), 1.0, r"cov must have shape \(N, 2, 2\) = \(2, 2, 2\), got \(2, 2\)"),
        (_OK_MEAN, np.zeros((3, 2, 2)), 1.0, r"cov must have shape \(N, 2, 2\)"),
        (_OK_MEAN, _OK_COV, [1.0, 1.0, 1.0], r"radius must be a scalar or have shape \(N,\)"),
        ([[np.nan, 0.0], [0.0, 0.0]], _OK_COV, 1.0, "mean must be finite"),
        (_OK_MEAN, _OK_COV + np.array([[np.inf, 0.0], [0.0, 0.0]]), 1.0, "cov must be finite"),
        (_OK_MEAN, _OK_COV, 0.0, "radius must be finite and > 0"),
        (_OK_MEAN, _OK_COV, [1.0, -2.0], "radius must be finite and > 0"),
        (_OK_MEAN, _OK_COV + np.array([[0.0, 1e-3], [0.0, 0.0]]), 1.0, "symmetric"),
        (_OK_MEAN, _OK_COV - 1.5 * np.eye(2), 1.0, "positive semi-definite"),
        (_OK_MEAN, np.array([np.eye(2), [[1.0, 2.0], [2.0, 1.0]]]), 1.0, "positive semi-def"),
        (_OK_MEAN, np.array([np.eye(2), [[0.0, 1.0], [1.0, 0.0]]]), 1.0, "positive semi-def"),
    ],
)
def test_validation(mean, cov, radius, message):
    with pytest.raises(ValueError, match=message) as info:
        p_disc(mean, cov, radius)
    assert isinstance(info.value, InvalidInputError)


def test_empty_batch_and_scalar_radius():
    assert p_disc(np.zeros((0, 2)), np.zeros((0, 2, 2)), 1.0).shape == (0,)
    mean, cov = np.array([[0.3, 0.1], [2.0, 0.0]]), np.stack([np.eye(2), 0.5 * np.eye(2)])
    np.testing.assert_array_equal(p_disc(mean, cov, 1.5), p_disc(mean, cov, [1.5, 1.5]))
    assert p_disc(mean.tolist(), cov.tolist(), 1.5).dtype == np.float64


@pytest.mark.parametrize("k", [3.0, 30.0, 1e3, 1.2e5, 1e7])
@pytest.mark.parametrize(
    "cov",
    [
        np.diag([3.16227766e-12, 3.16227766e-14]),  # hypothesis found 1.0 for ~0 here
        np.diag([1e-14, 1e-12]),
        np.array([[1e-12, 3e-13], [3e-13, 2e-13]]),
    ],
)
def test_a_mean_outside_by_h_obeys_the_radial_tail_bound(cov, k):
    # The disc lies beyond h = |m| - R of the mean, so P <= P(|r - m| >= h) <=
    # exp(-h^2 / (2 lam_max)) (the chi-square tail with 2 degrees of freedom), for a
    # mean inside both one-dimensional strips |x| <= R, |y| <= R.
    direction = np.array([0.60784009, 0.94665486])
    direction /= np.linalg.norm(direction)
    lam = np.linalg.eigvalsh(cov)[-1]
    mean = direction * (1.0 + k * math.sqrt(lam))
    h = float(np.linalg.norm(mean)) - 1.0
    p = float(p_disc(mean[None], cov[None], 1.0)[0])
    assert 0.0 <= p <= math.exp(-(h * h) / (2 * lam)) * (1 + 1e-9)


def test_the_case_hypothesis_found_is_zero_not_one():
    # |m| = 1.125 with standard deviations of 1.8e-6 and 1.8e-7: 7e4 sigmas outside a
    # unit disc, yet inside both strips; the quadrature answered 1.
    mean = np.array([[0.60784009, 0.94665486]])
    cov = np.array([[[3.16227766e-12, 0.0], [0.0, 3.16227766e-14]]])
    assert p_disc(mean, cov, 1.0)[0] == 0.0


def _ref_log_chord_mass(alpha: float, width: float) -> float:
    """log(Phi(alpha) - Phi(alpha - width)) in 60-digit arithmetic from the float inputs
    (the width, not beta = width - alpha rounded: a narrow chord's mass is its width's)."""
    with mp.workdps(60):
        a, w = mp.mpf(alpha), mp.mpf(width)
        return float(mp.log(mp.ncdf(a) - mp.ncdf(a - w)))


def test_log_chord_mass_against_mpmath_in_every_branch():
    """Each way _log_chord_mass computes the normal mass of a chord, including on both
    sides of the switches between them: alpha > 0 (erf), narrow chords (Gauss-Legendre),
    wider ones from erfc and, beyond alpha = -20 sqrt(2), from erfcx; the upper argument
    past erfc's cap of 26. Absolute error of the log (the integrand's relative error)
    within a few ulps of max(1, |log|)."""
    reach = disc._ERFC_REACH
    rng = np.random.default_rng(17)
    alphas = np.concatenate(
        [
            rng.uniform(0.0, 9.0, 40),  # straddling 0
            -rng.uniform(0.0, 40.0, 80),  # lower tail
            [-reach * (1 + 1e-12), -reach * (1 - 1e-12), -reach, -0.0, 1e-300, -1e-300],
        ]
    )
    widths = np.concatenate([10.0 ** rng.uniform(-8, 1.5, alphas.size - 6), [3.0] * 6])
    betas = widths - alphas
    rows = [(a, b, w) for a, b, w in zip(alphas, betas, widths, strict=True) if b >= 0]
    # Narrow-chord switch w (w - 2 a) = 1 from both sides, and beta beyond the cap.
    for low in (-0.5, -3.0, -12.0):
        w0 = low + math.sqrt(low * low + 1.0)
        rows += [(low, w - low, w) for w in (w0 * (1 - 1e-9), w0, w0 * (1 + 1e-9))]
    rows += [(-2.0, 40.0, 38.0), (-20.0, 40.0, 20.0), (-30.0, 50.0, 20.0)]
    al, be, wi = (np.array(c) for c in zip(*rows, strict=True))
    with np.errstate(all="ignore"):
        got = disc._log_chord_mass(al, be, wi)
    ref = np.array([_ref_log_chord_mass(x, y) for x, y in zip(al, wi, strict=True)])
    err = np.abs(got - ref) / np.maximum(1.0, np.abs(ref))
    assert np.all(np.isfinite(got)) and err.max() <= 2e-14, (err.max(), rows[int(err.argmax())])
    # Every branch was exercised.
    inner = al > 0
    narrow = ~inner & (wi * (wi - 2 * al) <= 1)
    wide = ~inner & ~narrow
    assert inner.any() and narrow.any() and (wide & (al >= -reach)).any() and (al < -reach).any()
