//! Standard normal samples in `f32` by the ziggurat method (Marsaglia & Tsang, "The
//! ziggurat method for generating random variables", 2000), with 128 layers.
//!
//! Each 64-bit draw yields two samples: each 32-bit half gives the layer from its low 7
//! bits and the signed abscissa from its upper 25 bits, so the layer and the value never
//! share bits (the flaw Doornik, 2005, found in the original). The sampler is exact: the
//! rare draws outside a layer's rectangle fall back to the rejection test and the tail
//! algorithm.

use std::sync::OnceLock;

use rand::{Rng, RngCore};

const LAYERS: usize = 128;
/// The start of the tail, `r`.
const R: f64 = 3.442_619_855_899;
/// The area of each layer, `v`.
const V: f64 = 9.912_563_035_262_17e-3;
/// Scale of the 25-bit signed abscissa: values lie in `[−2²⁴, 2²⁴)`.
const M: f64 = 16_777_216.0;

struct Tables {
    k: [u32; LAYERS],
    w: [f32; LAYERS],
    f: [f32; LAYERS],
}

fn tables() -> &'static Tables {
    static TABLES: OnceLock<Tables> = OnceLock::new();
    TABLES.get_or_init(|| {
        let mut k = [0u32; LAYERS];
        let mut w = [0f32; LAYERS];
        let mut f = [0f32; LAYERS];
        let mut dn = R;
        let mut tn = dn;
        let q = V / (-0.5 * dn * dn).exp();
        k[0] = ((dn / q) * M) as u32;
        k[1] = 0;
        w[0] = (q / M) as f32;
        w[LAYERS - 1] = (dn / M) as f32;
        f[0] = 1.0;
        f[LAYERS - 1] = (-0.5 * dn * dn).exp() as f32;
        for i in (1..LAYERS - 1).rev() {
            dn = (-2.0 * (V / dn + (-0.5 * dn * dn).exp()).ln()).sqrt();
            k[i + 1] = ((dn / tn) * M) as u32;
            tn = dn;
            f[i] = (-0.5 * dn * dn).exp() as f32;
            w[i] = (dn / M) as f32;
        }
        Tables { k, w, f }
    })
}

/// One sample from 32 random bits, falling back to `rng` for the rare rejections.
#[inline(always)]
fn from_bits<R: RngCore + ?Sized>(t: &Tables, bits: u32, rng: &mut R) -> f32 {
    let layer = (bits & 0x7f) as usize;
    // Upper 25 bits as a signed integer in [−2²⁴, 2²⁴).
    let hz = (bits as i32) >> 7;
    if hz.unsigned_abs() < t.k[layer] {
        return hz as f32 * t.w[layer];
    }
    slow_path(t, hz, layer, rng)
}

#[cold]
fn slow_path<R: RngCore + ?Sized>(t: &Tables, mut hz: i32, mut layer: usize, rng: &mut R) -> f32 {
    loop {
        let x = hz as f32 * t.w[layer];
        if layer == 0 {
            // The tail beyond r (Marsaglia, 1964).
            loop {
                let u1: f64 = 1.0 - rng.random::<f64>();
                let u2: f64 = 1.0 - rng.random::<f64>();
                let xt = -u1.ln() / R;
                let yt = -u2.ln();
                if yt + yt >= xt * xt {
                    let v = (R + xt) as f32;
                    return if hz > 0 { v } else { -v };
                }
            }
        }
        let u: f32 = rng.random();
        if t.f[layer] + u * (t.f[layer - 1] - t.f[layer]) < (-0.5 * x * x).exp() {
            return x;
        }
        let bits = rng.next_u32();
        layer = (bits & 0x7f) as usize;
        hz = (bits as i32) >> 7;
        if hz.unsigned_abs() < t.k[layer] {
            return hz as f32 * t.w[layer];
        }
    }
}

/// A handle on the ziggurat tables, to hoist their lookup out of hot loops.
#[derive(Clone, Copy)]
pub struct NormalSampler {
    tables: &'static Tables,
}

impl Default for NormalSampler {
    fn default() -> Self {
        Self::new()
    }
}

impl std::fmt::Debug for NormalSampler {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("NormalSampler")
    }
}

impl NormalSampler {
    /// The sampler (the tables are built once per process).
    #[inline]
    pub fn new() -> Self {
        Self { tables: tables() }
    }

    /// One standard normal sample.
    #[inline(always)]
    pub fn one<R: RngCore + ?Sized>(&self, rng: &mut R) -> f32 {
        from_bits(self.tables, rng.next_u32(), rng)
    }

    /// Two independent standard normal samples from one 64-bit draw.
    #[inline(always)]
    pub fn pair<R: RngCore + ?Sized>(&self, rng: &mut R) -> (f32, f32) {
        let bits = rng.next_u64();
        let a = from_bits(self.tables, bits as u32, rng);
        let b = from_bits(self.tables, (bits >> 32) as u32, rng);
        (a, b)
    }

    /// Two independent vectors of `N(0, I₃)`: the halves of a 6D tangent-space sample.
    #[inline(always)]
    pub fn six<R: RngCore + ?Sized>(&self, rng: &mut R) -> ([f32; 3], [f32; 3]) {
        let (a, b) = self.pair(rng);
        let (c, d) = self.pair(rng);
        let (e, f) = self.pair(rng);
        ([a, b, c], [d, e, f])
    }
}

/// Two independent standard normal samples.
#[inline]
pub fn standard_normal_pair<R: RngCore + ?Sized>(rng: &mut R) -> (f32, f32) {
    NormalSampler::new().pair(rng)
}

/// One standard normal sample.
#[inline]
pub fn standard_normal<R: RngCore + ?Sized>(rng: &mut R) -> f32 {
    NormalSampler::new().one(rng)
}

/// Two independent vectors of `N(0, I₃)`.
#[inline]
pub fn standard_normal6<R: RngCore + ?Sized>(rng: &mut R) -> ([f32; 3], [f32; 3]) {
    NormalSampler::new().six(rng)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_xoshiro::Xoshiro256PlusPlus;

    #[test]
    fn moments_match_the_standard_normal() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
        let n = 400_000;
        let (mut s1, mut s2, mut s4, mut tail) = (0.0f64, 0.0f64, 0.0f64, 0usize);
        for _ in 0..n / 2 {
            let (a, b) = standard_normal_pair(&mut rng);
            for x in [f64::from(a), f64::from(b)] {
                s1 += x;
                s2 += x * x;
                s4 += x * x * x * x;
                if x.abs() > R {
                    tail += 1;
                }
            }
        }
        let nf = n as f64;
        assert!((s1 / nf).abs() < 0.01, "mean {}", s1 / nf);
        assert!((s2 / nf - 1.0).abs() < 0.01, "variance {}", s2 / nf);
        assert!((s4 / nf - 3.0).abs() < 0.05, "fourth moment {}", s4 / nf);
        // P(|x| > r) = 5.76e-4: the tail is sampled.
        let expected = 5.76e-4 * nf;
        assert!(
            (tail as f64 - expected).abs() < 5.0 * expected.sqrt(),
            "tail {tail}"
        );
    }
}
