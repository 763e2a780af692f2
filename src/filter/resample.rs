//! Resampling schemes: plain functions from normalised weights to ancestor indices.
//!
//! Each takes weights summing to one (they are renormalised by their total if not), the
//! number of draws `n`, and the filter's RNG, and writes `n` ancestor indices into `out`
//! in ascending order. All are O(N + n).

use rand::Rng;
use serde::{Deserialize, Serialize};

/// A resampling scheme, picked by name in configs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ResamplingScheme {
    /// Independent draws from the weights (highest variance).
    Multinomial,
    /// One uniform offset, `n` evenly spaced points (lowest variance in practice).
    #[default]
    Systematic,
    /// One uniform draw in each of `n` equal strata.
    Stratified,
    /// `⌊n wᵢ⌋` copies of each particle, the remainder drawn multinomially.
    Residual,
}

impl ResamplingScheme {
    /// Every scheme, in a fixed order.
    pub const ALL: [ResamplingScheme; 4] = [
        ResamplingScheme::Multinomial,
        ResamplingScheme::Systematic,
        ResamplingScheme::Stratified,
        ResamplingScheme::Residual,
    ];

    /// The name used in configs and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            ResamplingScheme::Multinomial => "multinomial",
            ResamplingScheme::Systematic => "systematic",
            ResamplingScheme::Stratified => "stratified",
            ResamplingScheme::Residual => "residual",
        }
    }

    /// Draws `n` ancestors from `weights` into `out`.
    pub fn resample<R: Rng + ?Sized>(
        self,
        weights: &[f64],
        n: usize,
        rng: &mut R,
        out: &mut Vec<usize>,
    ) {
        match self {
            ResamplingScheme::Multinomial => multinomial(weights, n, rng, out),
            ResamplingScheme::Systematic => systematic(weights, n, rng, out),
            ResamplingScheme::Stratified => stratified(weights, n, rng, out),
            ResamplingScheme::Residual => residual(weights, n, rng, out),
        }
    }
}

/// Walks the cumulative weights with ascending points `u_k ∈ [0, total)` given by `point`,
/// pushing for each point the index of the interval it falls in.
fn invert_cdf(
    weights: &[f64],
    n: usize,
    out: &mut Vec<usize>,
    mut point: impl FnMut(usize) -> f64,
) {
    out.clear();
    if weights.is_empty() || n == 0 {
        return;
    }
    out.reserve(n);
    let last = weights.len() - 1;
    let mut i = 0;
    let mut cumulative = weights[0];
    for k in 0..n {
        let u = point(k);
        while u >= cumulative && i < last {
            i += 1;
            cumulative += weights[i];
        }
        out.push(i);
    }
}

fn total(weights: &[f64]) -> f64 {
    weights.iter().sum::<f64>()
}

/// Multinomial resampling: `n` independent draws. The sorted uniforms come from
/// normalised cumulative sums of exponential spacings, so one pass over the weights
/// suffices.
pub fn multinomial<R: Rng + ?Sized>(weights: &[f64], n: usize, rng: &mut R, out: &mut Vec<usize>) {
    let t = total(weights);
    let mut spacings: Vec<f64> = (0..=n).map(|_| exponential(rng)).collect();
    let mut acc = 0.0;
    for s in spacings.iter_mut() {
        acc += *s;
        *s = acc;
    }
    let scale = t / acc;
    invert_cdf(weights, n, out, |k| spacings[k] * scale);
}

/// Systematic resampling: `u_k = (k + U) / n` with one `U ~ U[0, 1)`.
pub fn systematic<R: Rng + ?Sized>(weights: &[f64], n: usize, rng: &mut R, out: &mut Vec<usize>) {
    let t = total(weights);
    let u: f64 = rng.random();
    let step = t / n.max(1) as f64;
    invert_cdf(weights, n, out, |k| (k as f64 + u) * step);
}

/// Stratified resampling: `u_k = (k + U_k) / n` with independent `U_k ~ U[0, 1)`.
pub fn stratified<R: Rng + ?Sized>(weights: &[f64], n: usize, rng: &mut R, out: &mut Vec<usize>) {
    let t = total(weights);
    let step = t / n.max(1) as f64;
    invert_cdf(weights, n, out, |k| (k as f64 + rng.random::<f64>()) * step);
}

/// Residual resampling: `⌊n wᵢ⌋` deterministic copies, then the remaining `R` draws
/// multinomially from the residuals `n wᵢ − ⌊n wᵢ⌋`. The output is sorted.
pub fn residual<R: Rng + ?Sized>(weights: &[f64], n: usize, rng: &mut R, out: &mut Vec<usize>) {
    out.clear();
    let t = total(weights);
    if weights.is_empty() || n == 0 || t.is_nan() || t <= 0.0 {
        return;
    }
    let scale = n as f64 / t;
    let mut residuals = Vec::with_capacity(weights.len());
    let mut copies = Vec::with_capacity(weights.len());
    let mut deterministic = 0usize;
    for &w in weights {
        let expected = w * scale;
        let c = (expected.floor() as usize).min(n - deterministic);
        deterministic += c;
        copies.push(c);
        residuals.push((expected - c as f64).max(0.0));
    }
    let rest = n - deterministic;
    let mut extra = Vec::new();
    if rest > 0 {
        multinomial(&residuals, rest, rng, &mut extra);
    }
    out.reserve(n);
    let mut e = extra.iter().peekable();
    for (i, &c) in copies.iter().enumerate() {
        out.extend(std::iter::repeat_n(i, c));
        while e.next_if(|&&j| j == i).is_some() {
            out.push(i);
        }
    }
}

fn exponential<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    // 1 − U lies in (0, 1], so the logarithm is finite.
    -(1.0 - rng.random::<f64>()).ln()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_xoshiro::Xoshiro256PlusPlus;

    #[test]
    fn degenerate_weight_gives_one_ancestor() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
        let mut out = Vec::new();
        for scheme in ResamplingScheme::ALL {
            scheme.resample(&[0.0, 1.0, 0.0], 5, &mut rng, &mut out);
            assert_eq!(out, vec![1; 5], "{}", scheme.name());
        }
    }

    #[test]
    fn output_is_sorted_and_in_range() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
        let w = [0.1, 0.2, 0.05, 0.4, 0.25];
        let mut out = Vec::new();
        for scheme in ResamplingScheme::ALL {
            scheme.resample(&w, 17, &mut rng, &mut out);
            assert_eq!(out.len(), 17);
            assert!(out.windows(2).all(|p| p[0] <= p[1]));
            assert!(out.iter().all(|&i| i < w.len()));
        }
    }
}
