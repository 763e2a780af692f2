//! Resampling schemes: counts sum to N, are unbiased, and the low-variance schemes have
//! lower count variance than multinomial.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

use beliefscope::filter::ResamplingScheme;
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

fn weights() -> Vec<f64> {
    let raw = [0.31, 0.002, 0.07, 0.15, 0.0, 0.2, 0.018, 0.11, 0.09, 0.05];
    let total: f64 = raw.iter().sum();
    raw.iter().map(|w| w / total).collect()
}

/// Per particle, the mean and variance of its ancestor count over `draws` resamplings.
fn count_moments(
    scheme: ResamplingScheme,
    w: &[f64],
    n: usize,
    draws: usize,
    seed: u64,
) -> (Vec<f64>, Vec<f64>) {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut out = Vec::new();
    let mut sum = vec![0.0; w.len()];
    let mut sum_sq = vec![0.0; w.len()];
    for _ in 0..draws {
        scheme.resample(w, n, &mut rng, &mut out);
        assert_eq!(out.len(), n, "{} drew {} of {n}", scheme.name(), out.len());
        let mut counts = vec![0usize; w.len()];
        for &a in &out {
            counts[a] += 1;
        }
        assert_eq!(counts.iter().sum::<usize>(), n);
        for (i, &c) in counts.iter().enumerate() {
            sum[i] += c as f64;
            sum_sq[i] += (c * c) as f64;
        }
    }
    let m = draws as f64;
    let mean: Vec<f64> = sum.iter().map(|s| s / m).collect();
    let var = sum_sq
        .iter()
        .zip(&mean)
        .map(|(s, mu)| s / m - mu * mu)
        .collect();
    (mean, var)
}

#[test]
fn every_scheme_is_unbiased_within_a_statistical_bound() {
    let w = weights();
    let (n, draws) = (37, 4000);
    for scheme in ResamplingScheme::ALL {
        let (mean, _) = count_moments(scheme, &w, n, draws, 7);
        for (i, (&mu, &wi)) in mean.iter().zip(&w).enumerate() {
            let expected = n as f64 * wi;
            // Multinomial has the largest variance, N w (1 − w); five standard errors.
            let bound = 5.0 * (n as f64 * wi * (1.0 - wi) / draws as f64).sqrt() + 1e-9;
            assert!(
                (mu - expected).abs() <= bound,
                "{}: particle {i} mean count {mu:.4}, expected {expected:.4} ± {bound:.4}",
                scheme.name()
            );
        }
    }
}

#[test]
fn zero_weight_particles_are_never_drawn() {
    let w = weights();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
    let mut out = Vec::new();
    for scheme in ResamplingScheme::ALL {
        for _ in 0..200 {
            scheme.resample(&w, 50, &mut rng, &mut out);
            assert!(
                !out.contains(&4),
                "{} drew a zero-weight particle",
                scheme.name()
            );
        }
    }
}

#[test]
fn systematic_and_stratified_have_lower_count_variance_than_multinomial() {
    let w = weights();
    let (n, draws) = (37, 4000);
    let total_var = |scheme| {
        count_moments(scheme, &w, n, draws, 11)
            .1
            .iter()
            .sum::<f64>()
    };
    let multinomial = total_var(ResamplingScheme::Multinomial);
    let systematic = total_var(ResamplingScheme::Systematic);
    let stratified = total_var(ResamplingScheme::Stratified);
    let residual = total_var(ResamplingScheme::Residual);
    assert!(
        systematic < multinomial,
        "systematic {systematic} vs multinomial {multinomial}"
    );
    assert!(
        stratified < multinomial,
        "stratified {stratified} vs multinomial {multinomial}"
    );
    assert!(
        residual < multinomial,
        "residual {residual} vs multinomial {multinomial}"
    );
    // Systematic never deviates from N w by a full particle or more.
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
    let mut out = Vec::new();
    for _ in 0..500 {
        ResamplingScheme::Systematic.resample(&w, n, &mut rng, &mut out);
        for (i, &wi) in w.iter().enumerate() {
            let c = out.iter().filter(|&&a| a == i).count() as f64;
            assert!((c - n as f64 * wi).abs() < 1.0 + 1e-9);
        }
    }
}

#[test]
fn unnormalised_weights_are_handled_like_normalised_ones() {
    let w = weights();
    let scaled: Vec<f64> = w.iter().map(|x| x * 1234.5).collect();
    for scheme in ResamplingScheme::ALL {
        let mut a = Vec::new();
        let mut b = Vec::new();
        scheme.resample(&w, 25, &mut Xoshiro256PlusPlus::seed_from_u64(9), &mut a);
        scheme.resample(
            &scaled,
            25,
            &mut Xoshiro256PlusPlus::seed_from_u64(9),
            &mut b,
        );
        assert_eq!(a, b, "{}", scheme.name());
    }
}
