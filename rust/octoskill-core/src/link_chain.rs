//! An arm as a chain of links.
//!
//! Link `i` has the variables `[th_z, th_y, th_x, dL]`: its rotation
//! relative to the previous link's frame, `Q_i = Rz(th_z) Ry(th_y) Rx(th_x)`
//! (ZYX Euler angles), and its length `dL`, along its local z axis. With the
//! fixed base orientation `R_b`, the frames and points are
//!
//! ```text
//! R_0 = R_b Q_0,  R_i = R_{i-1} Q_i,  p_0 = 0,  p_{i+1} = p_i + dL_i R_i e_z.
//! ```
//!
//! [`forward_kinematics`] gives the points (and frames) of link variables;
//! [`decompose`] is its inverse, link variables from points: each link's
//! frame is the previous one turned by the smallest rotation onto the new
//! link direction (parallel transport, or Frenet frames on request), and
//! [`euler_zyx_angles`] reads the relative rotations back as angles.

use nalgebra::{Matrix3, Rotation3, Vector3};

use crate::error::{check_finite, check_len, invalid, size, Result};
use crate::parallel::for_each_item;

/// Frames per task; motions of fewer than two tasks run on the calling thread.
const PAR_MIN_FRAMES: usize = 64;

/// `Rz(a) Ry(b) Rx(c)`: nalgebra's roll-pitch-yaw rotation with roll `c`,
/// pitch `b` and yaw `a`.
#[inline]
pub fn euler_zyx(a: f64, b: f64, c: f64) -> Rotation3<f64> {
    Rotation3::from_euler_angles(c, b, a)
}

/// The ZYX Euler angles `[a, b, c]` of a rotation `r = Rz(a) Ry(b) Rx(c)`,
/// the inverse of [`euler_zyx`] for `|b| < pi / 2`:
///
/// ```text
/// a = atan2(r21, r11),  b = atan2(-r31, hypot(r11, r21)),  c = atan2(r32, r33)
/// ```
///
/// All three from `atan2`, accurate to round-off for every `b`, where
/// nalgebra's `euler_angles` takes `b = -asin(r31)`, which loses half the
/// digits near `|b| = pi / 2`. Any 3 x 3 matrix gives finite angles.
#[inline]
pub fn euler_zyx_angles(r: &Matrix3<f64>) -> [f64; 3] {
    [
        r[(1, 0)].atan2(r[(0, 0)]),
        (-r[(2, 0)]).atan2(r[(0, 0)].hypot(r[(1, 0)])),
        r[(2, 1)].atan2(r[(2, 2)]),
    ]
}

/// [`euler_zyx_angles`] of n matrices: `r` n x 3 x 3 (row major), `out` n x 3.
pub fn euler_zyx_angles_all(r: &[f64], out: &mut [f64]) -> Result<()> {
    if !r.len().is_multiple_of(9) {
        return Err(invalid(
            "r",
            format!("expected n x 3 x 3 values, got {}", r.len()),
        ));
    }
    check_len("out", out.len(), size("r", &[r.len() / 9, 3])?)?;
    check_finite("r", r)?;
    for (m, o) in r.chunks_exact(9).zip(out.chunks_exact_mut(3)) {
        o.copy_from_slice(&euler_zyx_angles(&Matrix3::from_row_slice(m)));
    }
    Ok(())
}

/// Write a rotation row major into `out` (9 values).
#[inline]
fn write_row_major(r: &Matrix3<f64>, out: &mut [f64]) {
    for row in 0..3 {
        for col in 0..3 {
            out[row * 3 + col] = r[(row, col)];
        }
    }
}

/// A base orientation: 9 finite values, row major, of a proper rotation.
fn base_rotation(name: &'static str, base: &[f64]) -> Result<Matrix3<f64>> {
    check_len(name, base.len(), 9)?;
    check_finite(name, base)?;
    let base = Matrix3::from_row_slice(base);
    let orth = (base.transpose() * base - Matrix3::identity()).amax();
    if orth > 1e-9 || base.determinant() < 0.0 {
        return Err(invalid(name, "must be a rotation matrix"));
    }
    Ok(base)
}

/// Forward kinematics of one pose: `x` holds n_links x 4 variables; writes
/// (n_links + 1) x 3 points and, if asked, n_links x 3 x 3 frames (row major).
pub(crate) fn pose(x: &[f64], base: &Matrix3<f64>, points: &mut [f64], frames: Option<&mut [f64]>) {
    let mut r = *base;
    let mut p = Vector3::zeros();
    points[..3].copy_from_slice(p.as_slice());
    let mut frames = frames;
    for (i, link) in x.chunks_exact(4).enumerate() {
        r *= euler_zyx(link[0], link[1], link[2]).matrix();
        p += r.column(2) * link[3];
        points[(i + 1) * 3..(i + 2) * 3].copy_from_slice(p.as_slice());
        if let Some(f) = frames.as_deref_mut() {
            write_row_major(&r, &mut f[i * 9..(i + 1) * 9]);
        }
    }
}

/// Forward kinematics of a motion: `x` is (n_frames, n_links, 4), `base` the
/// 3 x 3 base orientation (row major); writes `points` (n_frames,
/// n_links + 1, 3) and optionally `frames` (n_frames, n_links, 3, 3).
pub fn forward_kinematics(
    x: &[f64],
    n_links: usize,
    base: &[f64],
    points: &mut [f64],
    frames: Option<&mut [f64]>,
) -> Result<()> {
    if n_links == 0 {
        return Err(invalid("n_links", "needs at least one link"));
    }
    let per_frame = size("n_links", &[n_links, 4])?;
    if x.is_empty() || !x.len().is_multiple_of(per_frame) {
        return Err(invalid(
            "x",
            format!("expected n_frames x {n_links} x 4 values, got {}", x.len()),
        ));
    }
    let n_frames = x.len() / per_frame;
    check_len("base", base.len(), 9)?;
    check_len(
        "points",
        points.len(),
        size("n_links", &[n_frames, n_links + 1, 3])?,
    )?;
    check_finite("x", x)?;
    let base = base_rotation("base", base)?;
    if let Some(f) = &frames {
        check_len("frames", f.len(), n_frames * n_links * 9)?;
    }
    // Tasks of PAR_MIN_FRAMES frames; the pool only for two or more.
    let mut fs = frames.map(|f| f.chunks_mut(PAR_MIN_FRAMES * n_links * 9));
    let tasks: Vec<_> = x
        .chunks(PAR_MIN_FRAMES * n_links * 4)
        .zip(points.chunks_mut(PAR_MIN_FRAMES * (n_links + 1) * 3))
        .map(|(xt, pt)| (xt, pt, fs.as_mut().and_then(|it| it.next())))
        .collect();
    let share = n_frames >= 2 * PAR_MIN_FRAMES;
    for_each_item(tasks, share, |(xt, pt, mut ft)| {
        for (i, (xf, pf)) in xt
            .chunks(n_links * 4)
            .zip(pt.chunks_mut((n_links + 1) * 3))
            .enumerate()
        {
            let ff = ft
                .as_mut()
                .map(|f| &mut f[i * n_links * 9..(i + 1) * n_links * 9]);
            pose(xf, &base, pf, ff);
        }
    });
    Ok(())
}

/// How [`decompose`] chooses the link frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Frames {
    /// Rotation-minimising (parallel-transport) frames: each link's frame is
    /// the previous one turned by the smallest rotation onto the new link
    /// direction; robust through inflections and straight segments.
    Parallel,
    /// Frenet frames, as the paper draws them: the transported frame turned
    /// about its z so that x is the binormal of the link's neighbours; where
    /// the arm is straight (no binormal) the transported frame is kept.
    Frenet,
}

/// Why one frame of a motion cannot be decomposed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Refusal {
    /// A link of zero length (repeated points): it has no direction.
    ZeroLength,
    /// Link `i` turns back by 180 degrees onto the previous one (link 0:
    /// onto the base direction): the smallest rotation is undefined.
    TurnsBack(usize),
}

/// Turning by less than this from 180 degrees (`1 + cos`) is refused.
const TURN_BACK_TOL: f64 = 1e-9;

/// The smallest rotation taking unit vector `a` to unit vector `b`
/// (Rodrigues: `I + [v]x + [v]x^2 / (1 + c)`, `v = a x b`, `c = a . b`;
/// exact for any angle short of pi). `None` within [`TURN_BACK_TOL`] of pi.
#[inline]
fn min_rotation(a: &Vector3<f64>, b: &Vector3<f64>) -> Option<Matrix3<f64>> {
    let c = a.dot(b);
    if 1.0 + c < TURN_BACK_TOL {
        return None;
    }
    let vx = a.cross(b).cross_matrix();
    Some(Matrix3::identity() + vx + (vx * vx) / (1.0 + c))
}

/// One Newton step of the polar decomposition, `R (3 I - R^T R) / 2`: the
/// nearest rotation (the `U V^T` of an SVD) to second order in the distance
/// of `R` from orthonormal, which is round-off here; it keeps round-off from
/// accumulating along the chain.
#[inline]
fn reorthonormalise(r: &Matrix3<f64>) -> Matrix3<f64> {
    r * (Matrix3::identity() * 1.5 - (r.transpose() * r) * 0.5)
}

/// Turn the transported frame `r` about its z so that its x is the unit
/// binormal `a x b` (made orthogonal to z), if there is one.
#[inline]
fn frenet_twist(r: &mut Matrix3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) {
    let bn = a.cross(b);
    let norm = bn.norm();
    if norm > 1e-9 {
        let z: Vector3<f64> = r.column(2).into_owned();
        let mut bx = bn / norm;
        bx -= z * bx.dot(&z);
        bx /= bx.norm();
        r.set_column(0, &bx);
        r.set_column(1, &z.cross(&bx));
    }
}

/// Link variables of one pose: `pts` (n_s, 3) base to tip -> `x` (n_s - 1, 4).
fn decompose_one(
    pts: &[f64],
    base: &Matrix3<f64>,
    frames: Frames,
    u: &mut Vec<Vector3<f64>>,
    x: &mut [f64],
) -> std::result::Result<(), Refusal> {
    u.clear();
    for (p, q) in pts.chunks_exact(3).zip(pts.chunks_exact(3).skip(1)) {
        let seg = Vector3::new(q[0] - p[0], q[1] - p[1], q[2] - p[2]);
        u.push(seg);
    }
    let n_l = u.len();
    for (i, seg) in u.iter_mut().enumerate() {
        let dl = seg.norm();
        if dl <= 0.0 {
            return Err(Refusal::ZeroLength);
        }
        x[i * 4 + 3] = dl;
        *seg /= dl;
    }
    let mut prev = *base;
    for i in 0..n_l {
        let z: Vector3<f64> = prev.column(2).into_owned();
        let turn = min_rotation(&z, &u[i]).ok_or(Refusal::TurnsBack(i))?;
        let mut r = turn * prev;
        if frames == Frames::Frenet {
            frenet_twist(&mut r, &u[i.saturating_sub(1)], &u[(i + 1).min(n_l - 1)]);
        }
        let r = reorthonormalise(&r);
        let q = prev.transpose() * r;
        x[i * 4..i * 4 + 3].copy_from_slice(&euler_zyx_angles(&q));
        prev = r;
    }
    Ok(())
}

/// Link variables of a motion, the inverse of [`forward_kinematics`]:
/// `points` (n_frames, n_s, 3), base to tip with the base at the origin,
/// `base` the 3 x 3 base orientation (row major, the frame link 0 is
/// measured from); writes `x` (n_frames, n_s - 1, 4) of
/// `[th_z, th_y, th_x, dL]`.
///
/// Errors name the arguments as `octoskill.decompose` does: `arm` for the
/// points (non-finite, zero-length links, or a link that turns back by 180
/// degrees onto the previous one) and `base_rotation` (not a rotation, or
/// the first link turns back onto its z axis). When several frames fail,
/// the turn-back at the lowest link index is reported.
pub fn decompose(
    points: &[f64],
    n_s: usize,
    base: &[f64],
    frames: Frames,
    x: &mut [f64],
) -> Result<()> {
    if n_s < 2 {
        return Err(invalid("arm", "needs at least 2 points per frame"));
    }
    let per_frame = size("arm", &[n_s, 3])?;
    if points.is_empty() || !points.len().is_multiple_of(per_frame) {
        return Err(invalid(
            "arm",
            format!("expected n_t x {n_s} x 3 values, got {}", points.len()),
        ));
    }
    let n_frames = points.len() / per_frame;
    let n_l = n_s - 1;
    check_len("x", x.len(), size("arm", &[n_frames, n_l, 4])?)?;
    check_finite("arm", points)?;
    let base = base_rotation("base_rotation", base)?;
    let mut refusals: Vec<Option<Refusal>> = vec![None; n_frames.div_ceil(PAR_MIN_FRAMES)];
    let tasks: Vec<_> = points
        .chunks(PAR_MIN_FRAMES * per_frame)
        .zip(x.chunks_mut(PAR_MIN_FRAMES * n_l * 4))
        .zip(refusals.iter_mut())
        .collect();
    let share = n_frames >= 2 * PAR_MIN_FRAMES;
    for_each_item(tasks, share, |((pt, xt), refusal)| {
        let mut u = Vec::with_capacity(n_l);
        for (pf, xf) in pt.chunks(per_frame).zip(xt.chunks_mut(n_l * 4)) {
            if let Err(r) = decompose_one(pf, &base, frames, &mut u, xf) {
                *refusal = Some(match (*refusal, r) {
                    (Some(Refusal::TurnsBack(a)), Refusal::TurnsBack(b)) => {
                        Refusal::TurnsBack(a.min(b))
                    }
                    (Some(Refusal::ZeroLength), _) | (_, Refusal::ZeroLength) => {
                        Refusal::ZeroLength
                    }
                    (None, r) => r,
                });
            }
        }
    });
    let turn_back = "a link turns back by 180 degrees onto the previous one (or onto the base \
                     direction): no bending is that sharp";
    if refusals.contains(&Some(Refusal::ZeroLength)) {
        return Err(invalid("arm", "has zero-length links (repeated points)"));
    }
    let first = refusals
        .iter()
        .filter_map(|r| match r {
            Some(Refusal::TurnsBack(i)) => Some(*i),
            _ => None,
        })
        .min();
    match first {
        Some(0) => Err(invalid("base_rotation", turn_back)),
        Some(_) => Err(invalid("arm", turn_back)),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_chain_along_base_z() {
        let x = [0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.2];
        let mut p = [0.0; 9];
        let id = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        forward_kinematics(&x, 2, &id, &mut p, None).unwrap();
        assert_eq!(
            p,
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.30000000000000004]
        );
    }

    #[test]
    fn quarter_turns_about_x() {
        // Rotating the first link by -90 deg about x points it along +y.
        let h = std::f64::consts::FRAC_PI_2;
        let x = [0.0, 0.0, -h, 1.0, 0.0, 0.0, h, 1.0];
        let mut p = [0.0; 9];
        let id = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        forward_kinematics(&x, 2, &id, &mut p, None).unwrap();
        let want = [0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 1.0];
        for (a, b) in p.iter().zip(want) {
            assert!((a - b).abs() < 1e-15);
        }
    }

    /// Decomposing the points of a chain gives its variables back, and the
    /// angles of `euler_zyx` are its inverse.
    #[test]
    fn decompose_inverts_forward_kinematics() {
        let (n_t, n_l) = (3, 7);
        let x: Vec<f64> = (0..n_t * n_l * 4)
            .map(|k| match k % 4 {
                3 => 0.01 + 0.001 * (k % 5) as f64,
                j => 0.3 * ((k * 7 + j) as f64).sin(),
            })
            .collect();
        let base = euler_zyx(0.4, -0.3, 1.1);
        let b: Vec<f64> = base.matrix().transpose().as_slice().to_vec();
        let mut pts = vec![0.0; n_t * (n_l + 1) * 3];
        forward_kinematics(&x, n_l, &b, &mut pts, None).unwrap();
        let mut back = vec![0.0; x.len()];
        decompose(&pts, n_l + 1, &b, Frames::Parallel, &mut back).unwrap();
        let mut again = vec![0.0; pts.len()];
        forward_kinematics(&back, n_l, &b, &mut again, None).unwrap();
        let err = pts
            .iter()
            .zip(&again)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-15, "{err}");
        for (a, b) in x.chunks(4).zip(back.chunks(4)) {
            assert!((a[3] - b[3]).abs() < 1e-17);
        }
        for &(a, b, c) in &[(0.3, -1.2, 2.9), (-3.0, 1.5, 0.0), (1.0, 0.0, -0.5)] {
            let got = euler_zyx_angles(euler_zyx(a, b, c).matrix());
            for (g, w) in got.iter().zip([a, b, c]) {
                assert!((g - w).abs() < 1e-15, "{got:?}");
            }
        }
    }

    #[test]
    fn decompose_refusals_name_the_argument() {
        let id = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        let mut x = [0.0; 8];
        // Second link straight back down: refused, naming the arm.
        let back = [0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0];
        let e = decompose(&back, 3, &id, Frames::Parallel, &mut x).unwrap_err();
        assert!(e.to_string().starts_with("arm: a link turns back"), "{e}");
        // First link against the base z: naming the base.
        let down = [0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.1, -2.0];
        let e = decompose(&down, 3, &id, Frames::Frenet, &mut x).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("base_rotation: a link turns back"),
            "{e}"
        );
        let rep = [0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0];
        let e = decompose(&rep, 3, &id, Frames::Parallel, &mut x).unwrap_err();
        assert!(e.to_string().contains("zero-length"), "{e}");
        let e = decompose(
            &back,
            3,
            &[2.0, 0., 0., 0., 1., 0., 0., 0., 1.],
            Frames::Parallel,
            &mut x,
        );
        assert!(e.unwrap_err().to_string().starts_with("base_rotation:"));
    }

    #[test]
    fn bad_base_is_error() {
        let mut p = [0.0; 6];
        let x = [0.0, 0.0, 0.0, 1.0];
        assert!(
            forward_kinematics(&x, 1, &[2.0, 0., 0., 0., 1., 0., 0., 0., 1.], &mut p, None)
                .is_err()
        );
        assert!(forward_kinematics(&x, 0, &[1.0; 9], &mut p, None).is_err());
    }
}
