//! Importance weights: normalisation that never overflows, and the effective sample size.
//!
//! Evidence models return likelihoods `L ≥ 0` in linear space, so the filter normalises
//! `(L / max L)^(1/T)`, which is the log-sum-exp trick (`exp((ln L − ln max L)/T)`)
//! without a logarithm and an exponential per particle. [`normalize_log_weights`] is the
//! same for models that produce log-likelihoods.

/// Normalises `log_weights` into `weights` (summing to one) by the log-sum-exp trick and
/// returns the log of the mean unnormalised weight.
///
/// When no log-weight is finite and above `−∞` (every particle has zero likelihood), the
/// weights fall back to uniform and the function returns `None`: the set carries no
/// information, and treating its particles alike is the only unbiased choice.
/// `NaN` log-weights count as `−∞`; callers validate scores before weighting.
pub fn normalize_log_weights(log_weights: &[f64], weights: &mut Vec<f64>) -> Option<f64> {
    weights.clear();
    let n = log_weights.len();
    if n == 0 {
        return None;
    }
    let max = log_weights
        .iter()
        .copied()
        .filter(|w| !w.is_nan())
        .fold(f64::NEG_INFINITY, f64::max);
    if !max.is_finite() {
        weights.resize(n, 1.0 / n as f64);
        return None;
    }
    let mut total = 0.0;
    weights.extend(log_weights.iter().map(|&lw| {
        let w = if lw.is_nan() { 0.0 } else { (lw - max).exp() };
        total += w;
        w
    }));
    let inv = 1.0 / total;
    for w in weights.iter_mut() {
        *w *= inv;
    }
    Some(max + (total / n as f64).ln())
}

/// Normalised tempered weights `wᵢ ∝ Lᵢ^(1/T)` from non-negative finite likelihoods,
/// computed as `(Lᵢ / max L)^(1/T)` so that no likelihood over- or underflows (the same
/// guarantee as the log-sum-exp trick, without a logarithm per particle).
///
/// Returns `(ln mean(Lᵢ^(1/T)), Σ wᵢ²)`; the first is `None` when every likelihood is zero,
/// in which case the weights fall back to uniform. Callers validate the likelihoods first.
pub fn normalize_likelihoods(
    likelihoods: impl Iterator<Item = f64> + Clone,
    inv_temperature: f64,
    weights: &mut Vec<f64>,
) -> (Option<f64>, f64) {
    weights.clear();
    let max = likelihoods.clone().fold(0.0f64, f64::max);
    let n = likelihoods.clone().count();
    if n == 0 {
        return (None, 0.0);
    }
    if max.is_nan() || max <= 0.0 {
        weights.resize(n, 1.0 / n as f64);
        return (None, 1.0 / n as f64);
    }
    // A largest likelihood so small that its reciprocal overflows (a subnormal below
    // about 5.6·10⁻³⁰⁹) would give `∞` and `0 · ∞ = NaN` weights: such a set is first
    // scaled by an exact power of two. Otherwise the scale is one and changes no bit.
    let scale = if (1.0 / max).is_finite() {
        1.0
    } else {
        2f64.powi(600)
    };
    let inv_max = 1.0 / (max * scale);
    let mut total = 0.0;
    if inv_temperature == 1.0 {
        weights.extend(likelihoods.map(|l| {
            let w = l * scale * inv_max;
            total += w;
            w
        }));
    } else {
        weights.extend(likelihoods.map(|l| {
            let w = (l * scale * inv_max).powf(inv_temperature);
            total += w;
            w
        }));
    }
    let inv_total = 1.0 / total;
    let mut sum_sq = 0.0;
    for w in weights.iter_mut() {
        *w *= inv_total;
        sum_sq += *w * *w;
    }
    (
        Some(inv_temperature * max.ln() + (total / n as f64).ln()),
        sum_sq,
    )
}

/// The effective sample size `1 / Σ wᵢ²` of normalised weights, in `[1, N]`.
pub fn effective_sample_size(weights: &[f64]) -> f64 {
    let sum_sq: f64 = weights.iter().map(|w| w * w).sum();
    if sum_sq > 0.0 { 1.0 / sum_sq } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalises_huge_log_weights_without_overflow() {
        let mut w = Vec::new();
        let log_mean = normalize_log_weights(&[1000.0, 1000.0 + 2f64.ln()], &mut w);
        assert!((w[0] - 1.0 / 3.0).abs() < 1e-12 && (w[1] - 2.0 / 3.0).abs() < 1e-12);
        let expected = 1000.0 + (1.5f64).ln();
        assert!((log_mean.expect("finite") - expected).abs() < 1e-9);
    }

    #[test]
    fn all_zero_likelihoods_fall_back_to_uniform() {
        let mut w = Vec::new();
        assert!(normalize_log_weights(&[f64::NEG_INFINITY; 4], &mut w).is_none());
        assert_eq!(w, vec![0.25; 4]);
        assert!((effective_sample_size(&w) - 4.0).abs() < 1e-12);
    }

    #[test]
    fn linear_and_log_normalisation_agree() {
        let l = [1e-300, 3e-300, 0.0, 2e-300];
        let mut a = Vec::new();
        let mut b = Vec::new();
        for inv_t in [1.0, 0.25] {
            let (log_mean, sum_sq) = normalize_likelihoods(l.iter().copied(), inv_t, &mut a);
            let logs: Vec<f64> = l.iter().map(|x| x.ln() * inv_t).collect();
            let expected = normalize_log_weights(&logs, &mut b);
            for (x, y) in a.iter().zip(&b) {
                assert!((x - y).abs() < 1e-12, "{a:?} vs {b:?}");
            }
            let (lm, em) = (log_mean.expect("positive"), expected.expect("positive"));
            assert!((lm - em).abs() < 1e-9 * em.abs());
            assert!((sum_sq - b.iter().map(|w| w * w).sum::<f64>()).abs() < 1e-12);
        }
        let (none, _) = normalize_likelihoods([0.0; 3].into_iter(), 1.0, &mut a);
        assert!(none.is_none());
        assert_eq!(a, vec![1.0 / 3.0; 3]);
    }

    #[test]
    fn likelihoods_too_small_to_invert_still_give_weights() {
        // 1 / 1e-310 overflows to ∞; the weights must still be 1 : 3 : 0.
        assert!((1.0f64 / 1e-310).is_infinite());
        let mut w = Vec::new();
        for inv_t in [1.0, 0.5] {
            let (log_mean, sum_sq) =
                normalize_likelihoods([1e-310, 3e-310, 0.0].into_iter(), inv_t, &mut w);
            let expected: Vec<f64> = [1.0f64, 3.0, 0.0].map(|x| x.powf(inv_t)).to_vec();
            let total: f64 = expected.iter().sum();
            for (a, e) in w.iter().zip(&expected) {
                assert!((a - e / total).abs() < 1e-12, "{w:?}");
            }
            assert!(sum_sq.is_finite() && log_mean.is_some_and(f64::is_finite));
        }
        // The smallest subnormal alone.
        let (_, sum_sq) = normalize_likelihoods([f64::from_bits(1), 0.0].into_iter(), 1.0, &mut w);
        assert_eq!((w.clone(), sum_sq), (vec![1.0, 0.0], 1.0));
    }

    #[test]
    fn ess_of_a_single_heavy_particle_is_one() {
        assert_eq!(effective_sample_size(&[1.0, 0.0, 0.0]), 1.0);
    }
}
