"""Independent pure-numpy reference implementations for the cross-checks.

Written from the maths (DESIGN "Pipeline and maths", steps 3, 4, 6, 7, 9),
deliberately plain and without calling anything in ``octoskill``, so that a
mistake in the compiled kernels cannot be copied into the reference.
Kept in ``tests/`` on purpose: it is not part of the installed package.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import logsumexp

# --------------------------------------------------------------------------
# Step 6: Gaussian mixture regression
# --------------------------------------------------------------------------


def _conditional_components(means, covs, x, in_dims, out_dims):
    """Per component: log N(x | mu_I, S_II) (N, K), means m_k (N, K, d_out), C_k (K, d_out, d_out)."""
    means = np.asarray(means, dtype=float)
    covs = np.asarray(covs, dtype=float)
    x = np.asarray(x, dtype=float)
    i_idx = np.asarray(in_dims, dtype=int)
    o_idx = np.asarray(out_dims, dtype=int)
    n, d_in = x.shape
    k = means.shape[0]
    log_pdf = np.empty((n, k))
    m = np.empty((n, k, len(o_idx)))
    c = np.empty((k, len(o_idx), len(o_idx)))
    for j in range(k):
        s_ii = covs[j][np.ix_(i_idx, i_idx)]
        s_oi = covs[j][np.ix_(o_idx, i_idx)]
        s_oo = covs[j][np.ix_(o_idx, o_idx)]
        diff = x - means[j, i_idx]                       # (N, d_in)
        chol = np.linalg.cholesky(s_ii)
        z = np.linalg.solve(chol, diff.T)                # L^-1 (x - mu), (d_in, N)
        maha = np.sum(z * z, axis=0)
        log_det = 2.0 * np.sum(np.log(np.diag(chol)))
        log_pdf[:, j] = -0.5 * (maha + log_det + d_in * np.log(2.0 * np.pi))
        gain = np.linalg.solve(s_ii, s_oi.T).T           # S_OI S_II^-1
        m[:, j] = means[j, o_idx] + diff @ gain.T
        c[j] = s_oo - gain @ s_oi.T
    return log_pdf, m, c


def responsibilities_reference(priors, means, covs, x, in_dims):
    """h_k(x), shape (N, K), computed in the log domain."""
    means = np.asarray(means, dtype=float)
    priors = np.asarray(priors, dtype=float)
    log_pdf, _, _ = _conditional_components(means, covs, x, in_dims, [])
    with np.errstate(divide="ignore"):   # a zero prior is a legitimate -inf
        log_w = np.log(priors / priors.sum()) + log_pdf
    return np.exp(log_w - logsumexp(log_w, axis=1, keepdims=True))


def gmr_reference(priors, means, covs, x, in_dims, out_dims, cov_mode="moment"):
    """Conditional mean (N, d_out) and covariance (N, d_out, d_out).

    ``cov_mode="moment"``: sum_k h_k (C_k + m_k m_k^T) - m m^T (law of total
    covariance); ``"weighted"``: sum_k h_k^2 C_k (the paper's formula).
    """
    priors = np.asarray(priors, dtype=float)
    log_pdf, m, c = _conditional_components(means, covs, x, in_dims, out_dims)
    with np.errstate(divide="ignore"):
        log_w = np.log(priors / priors.sum()) + log_pdf
    h = np.exp(log_w - logsumexp(log_w, axis=1, keepdims=True))      # (N, K)
    mean = np.einsum("nk,nko->no", h, m)
    if cov_mode == "moment":
        # sum_k h_k (C_k + m_k m_k^T) - m m^T, evaluated in the algebraically
        # identical centred form sum_k h_k (C_k + (m_k - m)(m_k - m)^T): the
        # uncentred form loses about eps |m|^2 / |C| to cancellation, which
        # would make the reference, not the code under test, the weak side
        # for queries far from the data. (The uncentred form is what the
        # `gmr` package computes; test_gmr checks against it near the data.)
        dm = m - mean[:, None, :]
        cov = np.einsum("nk,kab->nab", h, c) + np.einsum("nk,nka,nkb->nab", h, dm, dm)
    elif cov_mode == "weighted":
        cov = np.einsum("nk,kab->nab", h * h, c)
    else:
        raise ValueError(cov_mode)
    return mean, cov


# --------------------------------------------------------------------------
# Elementary rotations
# --------------------------------------------------------------------------


def rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# --------------------------------------------------------------------------
# Step 3: link chain forward kinematics
# --------------------------------------------------------------------------


def chain_frames_reference(x, base):
    """World frames R_i of every link, shape (n_t, n_l, 3, 3)."""
    x = np.asarray(x, dtype=float)
    n_t, n_l, _ = x.shape
    out = np.empty((n_t, n_l, 3, 3))
    for t in range(n_t):
        r = np.asarray(base, dtype=float)
        for i in range(n_l):
            thz, thy, thx, _ = x[t, i]
            r = r @ rot_z(thz) @ rot_y(thy) @ rot_x(thx)
            out[t, i] = r
    return out


def chain_positions_reference(x, base):
    """Points base to tip, shape (n_t, n_l + 1, 3): p_0 = 0, p_{i+1} = p_i + dL_i R_i[:, 2]."""
    x = np.asarray(x, dtype=float)
    n_t, n_l, _ = x.shape
    frames = chain_frames_reference(x, base)
    pts = np.zeros((n_t, n_l + 1, 3))
    for t in range(n_t):
        for i in range(n_l):
            pts[t, i + 1] = pts[t, i] + x[t, i, 3] * frames[t, i][:, 2]
    return pts


# --------------------------------------------------------------------------
# Steps 4 and 7: attractor and double integration
# --------------------------------------------------------------------------


def default_substeps(kp, kv, dt):
    """Fewest Euler sub-steps with max(sqrt(kp), kv / 2) dt / n <= 0.5 (the documented rule)."""
    return max(1, math.ceil(max(math.sqrt(kp), 0.5 * kv) * dt / 0.5 - 1e-12))


def attractor_reference(x, dt, kp, kv, v0=None, substeps=1):
    """The attractor that makes :func:`integrate_reference` land on every x_{j+1}.

    Found by probing, not by algebra: one grid step of the integrator is
    affine in the held y_j, so it is run from (x_j, v_j) with y = 0 and
    y = 1, y_j solves the resulting line for x_{j+1}, and v_{j+1} is the
    velocity the step with that y_j ends with. The last sample has no
    successor: y = x + kv v / kp there (no acceleration). With one sub-step
    this is y = x + (kv v + a) / kp with backward differences v, a.
    """
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    h = dt / substeps
    v = np.zeros(x.shape[1:]) if v0 is None else np.array(v0, dtype=float).reshape(x.shape[1:])

    def step(xj, vj, yj):
        for _ in range(substeps):
            vj = vj + h * (kp * (yj - xj) - kv * vj)
            xj = xj + h * vj
        return xj, vj

    y = np.empty_like(x)
    for j in range(n - 1):
        x_at0, _ = step(x[j], v, 0.0)
        x_at1, _ = step(x[j], v, 1.0)
        y[j] = (x[j + 1] - x_at0) / (x_at1 - x_at0)
        _, v = step(x[j], v, y[j])
    y[n - 1] = x[n - 1] + kv * v / kp
    return y


def integrate_reference(y, dt, kp, kv, x0, v0, substeps):
    """Semi-implicit Euler, ``substeps`` steps of h = dt / substeps per grid
    step with y_j held: v += h (kp (y_j - x) - kv v); x += h v. x_0 = x0."""
    y = np.asarray(y, dtype=float)
    n = y.shape[0]
    h = dt / substeps
    out = np.empty_like(y)
    xc = np.array(x0, dtype=float, copy=True).reshape(y.shape[1:])
    vc = np.array(v0, dtype=float, copy=True).reshape(y.shape[1:])
    out[0] = xc
    for j in range(n - 1):
        for _ in range(substeps):
            vc = vc + h * (kp * (y[j] - xc) - kv * vc)
            xc = xc + h * vc
        out[j + 1] = xc
    return out


# --------------------------------------------------------------------------
# Step 9: constant-curvature module (Webster & Jones 2010, textbook form)
# --------------------------------------------------------------------------

# The textbook arc (L / beta) [cos a (1 - cos b), sin a (1 - cos b), sin b]
# loses digits to cancellation in 1 - cos b for small b (about eps / b^2
# relative), so below this threshold the Taylor series is used instead. At
# 1e-3 the textbook form is still good to ~1e-13 L and the truncated series
# (terms up to b^7) to ~1e-30 L.
_SERIES_BELOW = 1e-3


def cc_transform_reference(alpha, beta, length):
    """4 x 4 transform of one module (scalars in, (4, 4) out)."""
    a, b, ell = float(alpha), float(beta), float(length)
    if abs(b) < _SERIES_BELOW:
        b2 = b * b
        one_minus_cos_over_b = b / 2 - b * b2 / 24 + b * b2 * b2 / 720 - b * b2 ** 3 / 40320
        sin_over_b = 1 - b2 / 6 + b2 * b2 / 120 - b2 ** 3 / 5040
        p = ell * np.array([np.cos(a) * one_minus_cos_over_b,
                            np.sin(a) * one_minus_cos_over_b,
                            sin_over_b])
    else:
        p = (ell / b) * np.array([np.cos(a) * (1 - np.cos(b)),
                                  np.sin(a) * (1 - np.cos(b)),
                                  np.sin(b)])
    t = np.eye(4)
    t[:3, :3] = rot_z(a) @ rot_y(b) @ rot_z(-a)
    t[:3, 3] = p
    return t


def cc_chain_reference(params):
    """Cumulative transforms T_1 T_2 ... of one configuration (n_modules, 3) -> list of (4, 4)."""
    acc = np.eye(4)
    out = []
    for a, b, ell in np.asarray(params, dtype=float):
        acc = acc @ cc_transform_reference(a, b, ell)
        out.append(acc.copy())
    return out


def _cc_ends_complex(params):
    """Module end points (n_modules, 3) of one chain, in complex arithmetic (for the complex step)."""
    acc_r, acc_p, ends = np.eye(3, dtype=complex), np.zeros(3, dtype=complex), []
    for a, b, ell in params:
        if abs(b.real) < _SERIES_BELOW:
            b2 = b * b
            off = b / 2 - b * b2 / 24 + b * b2 * b2 / 720 - b * b2 ** 3 / 40320
            along = 1 - b2 / 6 + b2 * b2 / 120 - b2 ** 3 / 5040
        else:
            # 2 sin^2(b/2), not 1 - cos(b): its lost digits would reach the derivative.
            off, along = 2 * np.sin(b / 2) ** 2 / b, np.sin(b) / b
        acc_p = acc_p + acc_r @ (ell * np.array([np.cos(a) * off, np.sin(a) * off, along]))
        acc_r = acc_r @ rot_z(a) @ rot_y(b) @ rot_z(-a)
        ends.append(acc_p)
    return np.array(ends)


def cc_end_jacobians_reference(params, h=1e-20):
    """d(module end points)/d[alpha, beta, L] of one chain (n_modules, 3) -> (n_modules, 3, 3 n_modules).

    By the complex step, Im f(x + i h e_j) / h, which has no subtraction and
    so is exact to round-off for any h this small; it differentiates the
    kinematics as written, not the Rust kernel's closed form.
    """
    p = np.asarray(params, dtype=float)
    n = p.size
    jac = np.empty(p.shape[:1] + (3, n))
    for j in range(n):
        q = p.astype(complex).ravel()
        q[j] += 1j * h
        jac[:, :, j] = _cc_ends_complex(q.reshape(p.shape)).imag / h
    return jac


def clip_modules_reference(params, l0, max_stretch, max_bending):
    """Module parameters (..., 3) onto the limits, and whether each moved (...,).

    A negative beta is first written as the same arc, |beta| towards
    alpha + pi (no move); then beta is clipped to [0, max_bending] and L to
    [L0, max_stretch L0].
    """
    p = np.array(params, dtype=float, copy=True)
    neg = p[..., 1] < 0
    p[..., 0] = np.where(neg, p[..., 0] + np.pi, p[..., 0])
    p[..., 1] = np.abs(p[..., 1])
    clipped = p.copy()
    clipped[..., 1] = np.minimum(p[..., 1], max_bending)
    clipped[..., 2] = np.clip(p[..., 2], l0, max_stretch * l0)
    return clipped, (clipped != p).any(axis=-1)


def within_limits_reference(params, l0, max_stretch, max_bending, rtol=1e-12):
    """Whether every module of each configuration (..., n_modules, 3) is within the limits."""
    p = np.asarray(params, dtype=float)
    b, ell = p[..., 1], p[..., 2]
    ok = ((b >= 0) & (b <= max_bending * (1 + rtol))
          & (ell >= l0 * (1 - rtol)) & (ell <= max_stretch * l0 * (1 + rtol)))
    return ok.all(axis=-1)


def to_uve_reference(params, l0):
    """[alpha, beta, L] -> [beta cos alpha, beta sin alpha, L / L0 - 1]."""
    a, b, ell = params[..., 0], params[..., 1], params[..., 2]
    return np.stack([b * np.cos(a), b * np.sin(a), ell / l0 - 1.0], axis=-1)


def from_uve_reference(uve, l0):
    """[u, v, e] -> [atan2(v, u), hypot(u, v), L0 (1 + e)]."""
    u, v, e = uve[..., 0], uve[..., 1], uve[..., 2]
    return np.stack([np.arctan2(v, u), np.hypot(u, v), l0 * (1.0 + e)], axis=-1)


# --------------------------------------------------------------------------
# Step 3, inverse: points -> link variables (the numpy implementation that
# octoskill.decompose used before it moved to the Rust core)
# --------------------------------------------------------------------------


def euler_zyx_reference(q):
    """ZYX Euler angles [th_z, th_y, th_x] of rotations q (..., 3, 3), R = Rz Ry Rx."""
    thz = np.arctan2(q[..., 1, 0], q[..., 0, 0])
    thy = np.arctan2(-q[..., 2, 0], np.hypot(q[..., 0, 0], q[..., 1, 0]))
    thx = np.arctan2(q[..., 2, 1], q[..., 2, 2])
    return np.stack([thz, thy, thx], axis=-1)


def _min_rotation(a, b):
    """Smallest rotation taking unit vectors a to b, batched (n, 3) -> (n, 3, 3) (Rodrigues)."""
    v = np.cross(a, b)
    c = np.einsum("ij,ij->i", a, b)
    if (1.0 + c < 1e-9).any():
        raise ValueError("a link turns back by 180 degrees onto the previous one (or onto the base "
                         "direction): no bending is that sharp")
    vx = np.zeros((len(a), 3, 3))
    vx[:, 0, 1], vx[:, 0, 2] = -v[:, 2], v[:, 1]
    vx[:, 1, 0], vx[:, 1, 2] = v[:, 2], -v[:, 0]
    vx[:, 2, 0], vx[:, 2, 1] = -v[:, 1], v[:, 0]
    return np.eye(3) + vx + (vx @ vx) / (1.0 + c)[:, None, None]


def _frenet_twist(r, u, i):
    """Turn transported frames r (n_t, 3, 3) about their z so that x is the binormal."""
    n_l = u.shape[1]
    a, b = u[:, max(i - 1, 0)], u[:, min(i + 1, n_l - 1)]
    bn = np.cross(a, b)
    norm = np.linalg.norm(bn, axis=1)
    ok = norm > 1e-9
    out = r.copy()
    if ok.any():
        bx = bn[ok] / norm[ok, None]
        z = r[ok, :, 2]
        bx -= np.einsum("ij,ij->i", bx, z)[:, None] * z
        bx /= np.linalg.norm(bx, axis=1, keepdims=True)
        out[ok, :, 0] = bx
        out[ok, :, 1] = np.cross(z, bx)
    return out


def decompose_reference(points, base, frames="parallel"):
    """Link variables x (n_t, n_s - 1, 4) of points (n_t, n_s, 3) measured from ``base`` (3, 3).

    Each link's frame is the previous one turned by the smallest rotation
    onto the link direction (and, for ``"frenet"``, about its z onto the
    binormal), re-orthonormalised by an SVD; the relative rotations are read
    as ZYX Euler angles. Raises ValueError naming ``base_rotation`` (first
    link) or ``arm`` for a link that turns back by 180 degrees.
    """
    points = np.asarray(points, dtype=float)
    seg = np.diff(points, axis=1)
    dl = np.linalg.norm(seg, axis=2)
    u = seg / dl[..., None]
    n_t, n_l = dl.shape
    rb = np.asarray(base, dtype=float)
    rot = np.empty((n_t, n_l, 3, 3))
    prev = np.broadcast_to(rb, (n_t, 3, 3))
    for i in range(n_l):
        try:
            r = _min_rotation(prev[:, :, 2], u[:, i]) @ prev
        except ValueError as exc:
            raise ValueError(f"{'base_rotation' if i == 0 else 'arm'}: {exc}") from None
        if frames == "frenet":
            r = _frenet_twist(r, u, i)
        uu, _, vv = np.linalg.svd(r)
        rot[:, i] = uu @ vv
        prev = rot[:, i]
    q = np.empty_like(rot)
    q[:, 0] = rb.T @ rot[:, 0]
    q[:, 1:] = np.swapaxes(rot[:, :-1], -1, -2) @ rot[:, 1:]
    return np.concatenate([euler_zyx_reference(q), dl[..., None]], axis=-1)


# --------------------------------------------------------------------------
# Step 11: the module motion of one rollout
# --------------------------------------------------------------------------


def rollout_uve_reference(priors, residual_cov, s, module_of_link, n_t, kp, kv, substeps, policy,
                          x0=None, v0=None):
    """Module motion [u, v, e] (n_t, n_modules, 3) of a policy vector, before the limits.

    The policy's GMM (centres, then first eigencomponents w added to the
    residual covariances as w w^T) is regressed on the (s, t) grid, averaged
    over each module's links and integrated (``substeps`` Euler steps per
    grid step) from x0 (default: the attractor at t = 0) with velocity v0
    (default: 0).
    """
    k, d = len(priors), 5
    policy = np.asarray(policy, dtype=float)
    means = policy[:k * d].reshape(k, d)
    w = policy[k * d:].reshape(k, d)
    ridge = 1e-12 * (w * w).sum(axis=1)[:, None, None] * np.eye(d)   # as the core's rebuild
    cov = np.asarray(residual_cov) + w[:, :, None] * w[:, None, :] + ridge
    tt, ss = np.meshgrid(np.linspace(0, 1, n_t), s, indexing="ij")
    q = np.column_stack([ss.ravel(), tt.ravel()])
    y, _ = gmr_reference(priors, means, cov, q, [0, 1], [2, 3, 4])
    y = y.reshape(n_t, len(s), 3)
    mol = np.asarray(module_of_link)
    n_m = mol.max() + 1
    ym = np.stack([y[:, mol == m].mean(axis=1) for m in range(n_m)], axis=1)
    dt = 1.0 / (n_t - 1)
    return integrate_reference(ym, dt, kp, kv, ym[0] if x0 is None else x0,
                               np.zeros((n_m, 3)) if v0 is None else v0, substeps)


def rollout_motion_reference(priors, residual_cov, s, module_of_link, n_t, kp, kv, substeps, l0,
                             max_stretch, max_bending, policy, x0=None, v0=None):
    """Module parameters [alpha, beta, L] (n_t, n_modules, 3) of a policy vector: its
    :func:`rollout_uve_reference` mapped to [alpha, beta, L] and clipped onto the limits."""
    x = rollout_uve_reference(priors, residual_cov, s, module_of_link, n_t, kp, kv, substeps, policy, x0, v0)
    return clip_modules_reference(from_uve_reference(x, l0), l0, max_stretch, max_bending)[0]


def tips_between_steps_reference(motion, l0, times):
    """Tips (n_times, 3) of a motion [alpha, beta, L] (n_t, n_modules, 3) over normalised time,
    at ``times``: each module's [u, v, e] interpolated linearly between the time steps."""
    motion = np.asarray(motion, dtype=float)
    t = np.linspace(0, 1, len(motion))
    uve = to_uve_reference(motion, l0)
    out = []
    for te in times:
        q = np.array([[np.interp(te, t, uve[:, m, c]) for c in range(3)] for m in range(motion.shape[1])])
        out.append(cc_chain_reference(from_uve_reference(q, l0))[-1][:3, 3])
    return np.array(out)
