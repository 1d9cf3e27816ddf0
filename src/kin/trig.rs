//! `sin` and `cos` of an angle in degrees for the daemon's forward kinematics: reduced exactly
//! by whole quarter turns in degrees, then fdlibm's kernel polynomials (as in musl's `__sin`
//! and `__cos`) on the remainder in radians. Inline and branch-free in the common case, so six
//! joint angles cost a fraction of six calls into libm, and at least as accurate as
//! `x.to_radians().sin_cos()` (the reduction in degrees is exact; converting a large angle to
//! radians first rounds it).

/// `1.5 * 2^52`: adding and subtracting it rounds an f64 of magnitude below 2^51 to an integer.
const ROUND_MAGIC: f64 = 6_755_399_441_055_744.0;

/// Beyond this magnitude (deg) the fast path hands over to libm.
const FAST_LIMIT_DEG: f64 = 1.0e9;

/// `(sin x, cos x)` for `x` in degrees.
#[inline]
pub(crate) fn sin_cos_deg(x: f64) -> (f64, f64) {
    let (s, c) = sin_cos_deg_n(&[x]);
    (s[0], c[0])
}

/// `sin` and `cos` of `N` angles in degrees, computed lane by lane without branches (so that
/// the compiler keeps them in SIMD registers); an angle that is NaN, infinite or beyond 1e9
/// deg is then recomputed by libm. Each angle's result depends on that angle alone.
#[inline]
pub fn sin_cos_deg_n<const N: usize>(x: &[f64; N]) -> ([f64; N], [f64; N]) {
    let (mut sin, mut cos) = sin_cos_deg_fast(x);
    if !x.iter().all(|v| v.abs() < FAST_LIMIT_DEG) {
        by_libm_where_needed(x, &mut sin, &mut cos);
    }
    (sin, cos)
}

/// Recomputes by libm the angles the fast path is not right for. Out of line and cold, so that
/// the compiler does not turn it into libm calls on every lane followed by a select.
#[cold]
#[inline(never)]
fn by_libm_where_needed<const N: usize>(x: &[f64; N], sin: &mut [f64; N], cos: &mut [f64; N]) {
    for i in 0..N {
        if x[i].is_nan() || x[i].abs() >= FAST_LIMIT_DEG {
            (sin[i], cos[i]) = x[i].to_radians().sin_cos();
        }
    }
}

/// The branch-free path of [`sin_cos_deg_n`], right for `|x| < FAST_LIMIT_DEG`.
#[inline(always)]
fn sin_cos_deg_fast<const N: usize>(x: &[f64; N]) -> ([f64; N], [f64; N]) {
    let (mut sin, mut cos) = ([0.0; N], [0.0; N]);
    for i in 0..N {
        // n = round(x / 90); the low bits of the shifted sum are n mod 4 (two's complement).
        let shifted = x[i] * (1.0 / 90.0) + ROUND_MAGIC;
        let n = shifted - ROUND_MAGIC;
        let quadrant = shifted.to_bits() & 3;
        // Exact: x and 90 n are multiples of ulp(x) and |x - 90 n| <= 45 <= |x| or x is small.
        let t = (x[i] - n * 90.0) * (std::f64::consts::PI / 180.0);
        let (s, c) = (kernel_sin(t).to_bits(), kernel_cos(t).to_bits());
        // x = t + n 90 deg: (s, c), (c, -s), (-s, -c), (-c, s) for n mod 4 = 0, 1, 2, 3.
        let swap = 0u64.wrapping_sub(quadrant & 1);
        let sin_sign = (quadrant & 2) << 62;
        let cos_sign = ((quadrant + 1) & 2) << 62;
        sin[i] = f64::from_bits(((s & !swap) | (c & swap)) ^ sin_sign);
        cos[i] = f64::from_bits(((c & !swap) | (s & swap)) ^ cos_sign);
    }
    (sin, cos)
}

/// `sin t` for `|t| <= pi / 4` (fdlibm `__kernel_sin` without the tail term).
#[inline(always)]
fn kernel_sin(x: f64) -> f64 {
    const S1: f64 = -1.666_666_666_666_663_2e-1;
    const S2: f64 = 8.333_333_333_322_49e-3;
    const S3: f64 = -1.984_126_982_985_795e-4;
    const S4: f64 = 2.755_731_370_707_006_8e-6;
    const S5: f64 = -2.505_076_025_340_686_3e-8;
    const S6: f64 = 1.589_690_995_211_55e-10;
    let z = x * x;
    let w = z * z;
    let r = S2 + z * (S3 + z * S4) + z * w * (S5 + z * S6);
    let v = z * x;
    x + v * (S1 + z * r)
}

/// `cos t` for `|t| <= pi / 4` (fdlibm `__kernel_cos` without the tail term).
#[inline(always)]
fn kernel_cos(x: f64) -> f64 {
    const C1: f64 = 4.166_666_666_666_66e-2;
    const C2: f64 = -1.388_888_888_887_411e-3;
    const C3: f64 = 2.480_158_728_947_673e-5;
    const C4: f64 = -2.755_731_435_139_066_3e-7;
    const C5: f64 = 2.087_572_321_298_175e-9;
    const C6: f64 = -1.135_964_755_778_819_5e-11;
    let z = x * x;
    let w = z * z;
    let r = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6));
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    w + (((1.0 - w) - hz) + z * r)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against libm evaluated on the exactly reduced angle (the reference is then accurate to
    /// an ulp), over whole turns in both directions and the quarter-turn boundaries.
    #[test]
    fn agrees_with_libm_to_an_ulp_or_two() {
        let mut worst = 0.0f64;
        let mut check = |x: f64| {
            let (s, c) = sin_cos_deg(x);
            let r = (x - 360.0 * (x / 360.0).round()).to_radians();
            let (rs, rc) = r.sin_cos();
            worst = worst.max((s - rs).abs()).max((c - rc).abs());
        };
        for k in -2_000_000..=2_000_000 {
            check(k as f64 * 3.6e-4);
        }
        for k in -16..=16 {
            let q = k as f64 * 45.0;
            for d in [-1e-9, -1e-300, 0.0, 1e-300, 1e-9] {
                check(q + d);
            }
        }
        assert!(worst < 6.7e-16, "largest difference {worst:e}");
        // Exact where the answer is exact.
        assert_eq!(sin_cos_deg(90.0), (1.0, 0.0));
        assert_eq!(sin_cos_deg(-180.0), (-0.0, -1.0));
        assert_eq!(sin_cos_deg(0.0), (0.0, 1.0));
    }

    #[test]
    fn huge_and_non_finite_angles_take_the_libm_path() {
        assert!(sin_cos_deg(f64::NAN).0.is_nan());
        assert!(sin_cos_deg(f64::INFINITY).1.is_nan());
        let x = 3.0e12;
        assert_eq!(sin_cos_deg(x), x.to_radians().sin_cos());
    }
}
