//! Sums of a [`Kde`]'s Gaussian kernels, vectorised and the same bit for bit on every CPU.
//!
//! Belief propagation evaluates a learned density at every pair of particles: each
//! message sums the pairwise KDE over `N` senders for each of `N` receivers, and each
//! proposal density sums the time or pairwise sampler's KDE over the particles it was drawn
//! about, so a frame of the 29-link graph at `N = 100` costs about 10⁸ kernels (96 centres
//! each). [`KernelSum`] lays a KDE's centres out as arrays of `x`, `y` and `z` padded to
//! [`LANES`], computes the exponential with its own polynomial ([`exp_neg`]) and adds the
//! kernels into [`LANES`] partial sums reduced in a fixed order, so that the compiler
//! vectorises the loop; it is compiled for AVX2 and AVX-512 too and chosen at run time, as
//! the renderer is. Every variant runs the same IEEE operations (Rust never fuses a
//! multiply and an add on its own), so they give the same sums bit for bit. The standard
//! library's `exp` calls the C library, whose last bit depends on the library and on
//! whether the CPU has FMA.
//!
//! The sums agree with [`Kde::density`] and [`Kde::sampler_density`] (which sum the
//! library's `exp` in `f64`) within a relative 10⁻⁵; the unit tests below and
//! `tests/bp.rs` check it.

use glam::Vec3;

use super::Kde;
use crate::simd::Isa;

/// The partial sums a kernel sum keeps, and the padding of the centres.
pub(crate) const LANES: usize = 16;

/// The coordinates of padding centres: not a number, so that every kernel of them is cut
/// (`r² < cut` is false) whatever the bandwidth.
const PAD: f32 = f32::NAN;

/// `e^{−t}` for `t ≥ 0` (and for a NaN `t`, some finite value), with a relative error
/// below 1.5·10⁻⁷ while `e^{−t}` is a normal `f32` (`t ≤ 80`; beyond, `e^{−80}`). Range
/// reduction by `ln 2` (in two parts, Cody and Waite's way) and a degree-7 Taylor polynomial
/// on `|r| ≤ ln 2 / 2`, all in plain `f32` multiplies and adds so that it vectorises and
/// gives the same bits wherever it runs.
#[inline(always)]
pub(crate) fn exp_neg(t: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // 1.5 · 2²³: adding it rounds to an integer held in the low mantissa bits.
    const SHIFT: f32 = 12_582_912.0;
    let x = if t < 80.0 { -t } else { -80.0 };
    let shifted = x * LOG2E + SHIFT;
    let k = shifted - SHIFT;
    // Wrapping integer arithmetic: it cannot wrap here (`ki` lies in [−116, 0]), and the
    // checked form of the tests' build would keep the lanes from being vectorised.
    let ki = (shifted.to_bits() as i32).wrapping_sub(SHIFT.to_bits() as i32);
    let r = (x - k * LN2_HI) - k * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0
                    + r * (1.0 / 24.0
                        + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))));
    // 2^k, k in [−116, 0]: a normal number.
    let scale = f32::from_bits((ki.wrapping_add(127) << 23) as u32);
    p * scale
}

/// A KDE's kernels laid out for summing: `scale · Σ_k [r_k² < cut] e^{−r_k² / 2h²}` with
/// `r_k` the distance from a displacement to centre `k`.
#[derive(Debug, Clone)]
pub(crate) struct KernelSum {
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
    inv_two_h2: f32,
    cut_r2: f32,
    scale: f64,
    middle: Vec3,
    reach2: f32,
    isa: Isa,
}

impl KernelSum {
    /// The kernels of [`Kde::density`] (before its floor): cut beyond `√18` bandwidths,
    /// the sum divided by the number of centres.
    pub(crate) fn density(kde: &Kde) -> Self {
        let h2 = kde.bandwidth_m * kde.bandwidth_m;
        let (middle, reach2) = kde.reach(false);
        Self::new(kde, 9.0 * 2.0 * h2, 1.0, middle, reach2)
    }

    /// The kernels of [`Kde::sampler_density`]: Gaussians that integrate to one, cut
    /// beyond five bandwidths.
    pub(crate) fn sampler(kde: &Kde) -> Self {
        let h2 = kde.bandwidth_m * kde.bandwidth_m;
        let norm = (2.0 * std::f64::consts::PI * f64::from(h2)).powf(-1.5);
        let (middle, reach2) = kde.reach(true);
        Self::new(kde, 25.0 * h2, norm, middle, reach2)
    }

    fn new(kde: &Kde, cut_r2: f32, norm: f64, middle: Vec3, reach2: f32) -> Self {
        let padded = kde.centres.len().div_ceil(LANES).max(1) * LANES;
        let column = |axis: usize| {
            let mut v: Vec<f32> = kde.centres.iter().map(|c| c[axis]).collect();
            v.resize(padded, PAD);
            v
        };
        let h2 = kde.bandwidth_m * kde.bandwidth_m;
        Self {
            x: column(0),
            y: column(1),
            z: column(2),
            inv_two_h2: 1.0 / (2.0 * h2),
            cut_r2,
            scale: norm / kde.centres.len().max(1) as f64,
            middle,
            reach2,
            isa: Isa::supported()[0],
        }
    }

    /// The same kernels summed on `isa` (which must be one of [`Isa::supported`]).
    #[cfg(test)]
    pub(crate) fn on(mut self, isa: Isa) -> Self {
        assert!(
            Isa::supported().contains(&isa),
            "{isa:?} is not supported here"
        );
        self.isa = isa;
        self
    }

    /// The scaled sum at displacement `d`.
    #[cfg(test)]
    pub(crate) fn at(&self, d: Vec3) -> f64 {
        self.weighted(Vec3::ZERO, -1.0, &[d], &[1.0], 0.0, 0.0)
    }

    /// `Σ_j ω_j · max(S(sign · (x − from_j)), floor)` over the `j` with `ω_j > skip`, with
    /// `S` the scaled sum; a pair farther from the centres than every kernel reaches
    /// gives `floor` without summing.
    #[allow(unsafe_code)] // Calls of functions compiled for instructions the CPU was checked for.
    pub(crate) fn weighted(
        &self,
        x: Vec3,
        sign: f32,
        from: &[Vec3],
        weights: &[f64],
        skip: f64,
        floor: f64,
    ) -> f64 {
        match self.isa {
            Isa::Baseline => self.weighted_with(x, sign, from, weights, skip, floor),
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `Isa::Avx2` is only chosen from `Isa::supported`, where the CPU has
            // AVX2.
            Isa::Avx2 => unsafe { self.weighted_avx2(x, sign, from, weights, skip, floor) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `Isa::Avx512` is only chosen from `Isa::supported`, where the CPU
            // has AVX2 and AVX-512F.
            Isa::Avx512 => unsafe { self.weighted_avx512(x, sign, from, weights, skip, floor) },
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn weighted_avx2(
        &self,
        x: Vec3,
        sign: f32,
        from: &[Vec3],
        weights: &[f64],
        skip: f64,
        floor: f64,
    ) -> f64 {
        self.weighted_with(x, sign, from, weights, skip, floor)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,avx512f")]
    fn weighted_avx512(
        &self,
        x: Vec3,
        sign: f32,
        from: &[Vec3],
        weights: &[f64],
        skip: f64,
        floor: f64,
    ) -> f64 {
        self.weighted_with(x, sign, from, weights, skip, floor)
    }

    #[inline(always)]
    fn weighted_with(
        &self,
        x: Vec3,
        sign: f32,
        from: &[Vec3],
        weights: &[f64],
        skip: f64,
        floor: f64,
    ) -> f64 {
        let mut total = 0.0;
        for (&f, &w) in from.iter().zip(weights) {
            if w > skip {
                let d = sign * (x - f);
                let v = if (d - self.middle).length_squared() > self.reach2 {
                    floor
                } else {
                    (self.scale * f64::from(self.sum_with(d))).max(floor)
                };
                total += w * v;
            }
        }
        total
    }

    /// `Σ_k [r_k² < cut] e^{−r_k² / 2h²}`, in [`LANES`] partial sums added pairwise.
    #[inline(always)]
    fn sum_with(&self, d: Vec3) -> f32 {
        let mut acc = [0f32; LANES];
        let (inv, cut) = (self.inv_two_h2, self.cut_r2);
        for ((cx, cy), cz) in self
            .x
            .chunks_exact(LANES)
            .zip(self.y.chunks_exact(LANES))
            .zip(self.z.chunks_exact(LANES))
        {
            for l in 0..LANES {
                let (dx, dy, dz) = (d.x - cx[l], d.y - cy[l], d.z - cz[l]);
                let r2 = dx * dx + dy * dy + dz * dz;
                let e = exp_neg(r2 * inv);
                acc[l] += if r2 < cut { e } else { 0.0 };
            }
        }
        let mut width = LANES;
        while width > 1 {
            width /= 2;
            for l in 0..width {
                acc[l] += acc[l + width];
            }
        }
        acc[0]
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)] // test code

    use rand::{Rng, SeedableRng};

    use super::*;
    use crate::filter::FilterRng;

    fn kde(seed: u64, centres: usize, bandwidth_m: f32) -> Kde {
        let mut rng = FilterRng::seed_from_u64(seed);
        Kde {
            centres: (0..centres)
                .map(|_| {
                    [
                        rng.random_range(-0.2..0.2),
                        rng.random_range(-0.1..0.3),
                        rng.random_range(-0.05..0.05),
                    ]
                })
                .collect(),
            bandwidth_m,
        }
    }

    #[test]
    fn exp_neg_is_accurate_over_its_range() {
        let mut worst = 0.0f64;
        for i in 0..=800_000 {
            let t = i as f32 * 1e-4;
            let exact = (-f64::from(t)).exp();
            let rel = ((f64::from(exp_neg(t)) - exact) / exact).abs();
            worst = worst.max(rel);
        }
        assert!(worst < 1.5e-7, "worst relative error {worst}");
        assert_eq!(exp_neg(0.0), 1.0);
        assert!(exp_neg(1e30).is_finite() && exp_neg(f32::NAN).is_finite());
        assert_eq!(exp_neg(1e30), exp_neg(80.0));
    }

    /// Both layouts agree with the KDE's own sums (the C library's `exp`, summed in
    /// `f64`), for centre counts that do and do not fill the lanes.
    #[test]
    fn the_sums_agree_with_the_kdes() {
        let mut rng = FilterRng::seed_from_u64(5);
        for (seed, centres, h) in [(1, 96, 0.03), (2, 7, 0.05), (3, 33, 0.01), (4, 1, 0.2)] {
            let kde = kde(seed, centres, h);
            let (density, sampler) = (KernelSum::density(&kde), KernelSum::sampler(&kde));
            let mut compared = 0;
            for _ in 0..4000 {
                let d = Vec3::new(
                    rng.random_range(-0.4..0.4),
                    rng.random_range(-0.3..0.5),
                    rng.random_range(-0.2..0.2),
                );
                let (want, got) = (kde.density(d), density.at(d).max(Kde::FLOOR));
                assert!((got - want).abs() <= 1e-5 * want, "{d}: {got} vs {want}");
                let (want, got) = (kde.sampler_density(d), sampler.at(d));
                assert!((got - want).abs() <= 1e-5 * want, "{d}: {got} vs {want}");
                compared += usize::from(want > 0.0);
            }
            assert!(compared > 100, "{compared} points inside the kernels");
        }
    }

    #[test]
    fn every_instruction_set_gives_the_same_bits() {
        // 90 centres: the last lanes are padding.
        let kde = kde(9, 90, 0.04);
        let mut rng = FilterRng::seed_from_u64(6);
        let from: Vec<Vec3> = (0..200)
            .map(|_| Vec3::new(rng.random(), rng.random(), rng.random()) * 0.4)
            .collect();
        let weights: Vec<f64> = (0..200).map(|_| rng.random()).collect();
        let x = Vec3::new(0.1, 0.2, 0.15);
        let sums: Vec<(u64, u64)> = Isa::supported()
            .into_iter()
            .map(|isa| {
                let d = KernelSum::density(&kde).on(isa);
                let s = KernelSum::sampler(&kde).on(isa);
                (
                    d.weighted(x, 1.0, &from, &weights, 0.1, Kde::FLOOR)
                        .to_bits(),
                    s.weighted(x, -1.0, &from, &weights, 0.0, 0.0).to_bits(),
                )
            })
            .collect();
        assert!(sums.windows(2).all(|w| w[0] == w[1]), "{sums:?}");
        assert!(f64::from_bits(sums[0].1) > 0.0);
    }
}
