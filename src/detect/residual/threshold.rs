//! Detection thresholds from false-alarm targets: the chi-square(1) quantile of the GLRT
//! statistic, with a Bonferroni share for the six joints. The tail probability is `libm`'s
//! complementary error function (the musl routine, correct to the last bits).

/// P(chi-square(1) > x).
pub(crate) fn chi2_1_survival(x: f64) -> f64 {
    if x <= 0.0 {
        1.0
    } else {
        libm::erfc((x / 2.0).sqrt())
    }
}

/// The x with P(chi-square(1) > x) = p (bisection on the survival function).
pub(crate) fn chi2_1_quantile_upper(p: f64) -> f64 {
    let p = p.clamp(1e-300, 1.0);
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    while chi2_1_survival(hi) > p {
        hi *= 2.0;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if chi2_1_survival(mid) > p {
            lo = mid
        } else {
            hi = mid
        }
    }
    0.5 * (lo + hi)
}

/// The GLRT threshold for a target of `events_per_hour` false decisions at `rate_hz` decisions
/// per second, over six joints (Bonferroni). Sliding windows are correlated, so this is
/// conservative for independent decisions.
pub fn threshold_for(events_per_hour: f64, rate_hz: f64) -> f64 {
    let per_decision = events_per_hour / (3600.0 * rate_hz);
    chi2_1_quantile_upper(per_decision / 6.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_quantiles() {
        // chi2(1): P(X > 3.841) = 0.05, P(X > 6.635) = 0.01, P(X > 10.828) = 0.001.
        for (x, p) in [
            (3.841_458_8, 0.05),
            (6.634_896_6, 0.01),
            (10.827_566, 0.001),
        ] {
            assert!((chi2_1_survival(x) - p).abs() < 1e-6, "{x}");
            assert!((chi2_1_quantile_upper(p) - x).abs() < 1e-3, "{p}");
        }
        // Far tails, against CPython's math.erfc (the thresholds live there): P(X > 30) and
        // P(X > 50), to 1e-12 relative.
        for (x, p) in [
            (30.0, 4.320_463_057_827_492e-8),
            (50.0, 1.537_459_794_428_035_1e-12),
        ] {
            assert!((chi2_1_survival(x) / p - 1.0).abs() < 1e-12, "{x}");
        }
        // One false event per 8 h at 250 Hz over six joints.
        let eta = threshold_for(1.0 / 8.0, 250.0);
        assert!(eta > 30.0 && eta < 40.0, "{eta}");
    }
}
