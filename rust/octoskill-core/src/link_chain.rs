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

use nalgebra::{Matrix3, Vector3};

use crate::error::{check_finite, check_len, invalid, size, Result};
use crate::parallel::for_each_item;

/// Frames per task; motions of fewer than two tasks run on the calling thread.
const PAR_MIN_FRAMES: usize = 64;

/// `Rz(a) Ry(b) Rx(c)`.
#[inline]
pub fn euler_zyx(a: f64, b: f64, c: f64) -> Matrix3<f64> {
    let (sa, ca) = a.sin_cos();
    let (sb, cb) = b.sin_cos();
    let (sc, cc) = c.sin_cos();
    Matrix3::new(
        ca * cb,
        ca * sb * sc - sa * cc,
        ca * sb * cc + sa * sc,
        sa * cb,
        sa * sb * sc + ca * cc,
        sa * sb * cc - ca * sc,
        -sb,
        cb * sc,
        cb * cc,
    )
}

/// Forward kinematics of one pose: `x` holds n_links x 4 variables; writes
/// (n_links + 1) x 3 points and, if asked, n_links x 3 x 3 frames (row major).
pub(crate) fn pose(x: &[f64], base: &Matrix3<f64>, points: &mut [f64], frames: Option<&mut [f64]>) {
    let mut r = *base;
    let mut p = Vector3::zeros();
    points[..3].copy_from_slice(p.as_slice());
    let mut frames = frames;
    for (i, link) in x.chunks_exact(4).enumerate() {
        r *= euler_zyx(link[0], link[1], link[2]);
        p += r.column(2) * link[3];
        points[(i + 1) * 3..(i + 2) * 3].copy_from_slice(p.as_slice());
        if let Some(f) = frames.as_deref_mut() {
            for row in 0..3 {
                for col in 0..3 {
                    f[i * 9 + row * 3 + col] = r[(row, col)];
                }
            }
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
    check_finite("base", base)?;
    let base = Matrix3::from_row_slice(base);
    let orth = (base.transpose() * base - Matrix3::identity()).amax();
    if orth > 1e-9 || base.determinant() < 0.0 {
        return Err(invalid("base", "must be a rotation matrix"));
    }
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
