//! Motion models: how a particle resampled from the belief moves between frames.

use glam::Vec3;
use serde::{Deserialize, Serialize};

use super::{FilterRng, Particle};
use crate::geometry::NormalSampler;

/// Moves particles over one frame interval. Noise values are per frame.
pub trait MotionModel: Send + Sync {
    /// Moves every particle by one step of `dt_s` seconds.
    fn propagate(&self, particles: &mut [Particle], dt_s: f32, rng: &mut FilterRng);
}

/// A random walk in SE(3): Gaussian noise in the tangent space, no drift.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RandomWalk {
    /// Translation σ per frame and axis, metres.
    pub translation_sigma_m: f64,
    /// Rotation σ per frame and axis, radians.
    pub rotation_sigma_rad: f64,
}

impl Default for RandomWalk {
    fn default() -> Self {
        Self {
            translation_sigma_m: 0.005,
            rotation_sigma_rad: 0.05,
        }
    }
}

/// Constant velocity with noise: each particle moves by its own velocity times `dt`, plus
/// pose noise; its velocity does a damped random walk, so that selection by the weights
/// keeps the velocities that explain the motion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ConstantVelocity {
    /// Translation σ per frame and axis, metres.
    pub translation_sigma_m: f64,
    /// Rotation σ per frame and axis, radians.
    pub rotation_sigma_rad: f64,
    /// Linear-velocity σ per frame and axis, metres per second.
    pub linear_velocity_sigma_m_s: f64,
    /// Angular-velocity σ per frame and axis, radians per second.
    pub angular_velocity_sigma_rad_s: f64,
    /// Share of the velocity lost each frame, in `[0, 1]`.
    pub damping: f64,
}

impl Default for ConstantVelocity {
    fn default() -> Self {
        Self {
            translation_sigma_m: 0.003,
            rotation_sigma_rad: 0.03,
            linear_velocity_sigma_m_s: 0.02,
            angular_velocity_sigma_rad_s: 0.2,
            damping: 0.1,
        }
    }
}

#[inline(always)]
fn normal6(normal: &NormalSampler, rng: &mut FilterRng) -> (Vec3, Vec3) {
    let (a, b) = normal.six(rng);
    (Vec3::from(a), Vec3::from(b))
}

impl MotionModel for RandomWalk {
    fn propagate(&self, particles: &mut [Particle], _dt_s: f32, rng: &mut FilterRng) {
        let (sigma_t, sigma_r) = (
            self.translation_sigma_m as f32,
            self.rotation_sigma_rad as f32,
        );
        let normal = NormalSampler::new();
        // Draw the noise in blocks first (a tight loop the CPU pipelines well), then apply.
        let mut noise = [([0f32; 3], [0f32; 3]); 64];
        for block in particles.chunks_mut(64) {
            for n in noise.iter_mut().take(block.len()) {
                *n = normal.six(rng);
            }
            for (p, (v, w)) in block.iter_mut().zip(&noise) {
                p.camera_from_object = p
                    .camera_from_object
                    .retract(Vec3::from(*v) * sigma_t, Vec3::from(*w) * sigma_r);
            }
        }
    }
}

impl MotionModel for ConstantVelocity {
    fn propagate(&self, particles: &mut [Particle], dt_s: f32, rng: &mut FilterRng) {
        let keep = 1.0 - self.damping.clamp(0.0, 1.0) as f32;
        let (sigma_t, sigma_r) = (
            self.translation_sigma_m as f32,
            self.rotation_sigma_rad as f32,
        );
        let (sigma_v, sigma_w) = (
            self.linear_velocity_sigma_m_s as f32,
            self.angular_velocity_sigma_rad_s as f32,
        );
        let normal = NormalSampler::new();
        for p in particles {
            let (nv, nw) = normal6(&normal, rng);
            let v = p.linear_velocity_m_s * dt_s + nv * sigma_t;
            let w = p.angular_velocity_rad_s * dt_s + nw * sigma_r;
            p.camera_from_object = p.camera_from_object.retract(v, w);
            let (dv, dw) = normal6(&normal, rng);
            p.linear_velocity_m_s = p.linear_velocity_m_s * keep + dv * sigma_v;
            p.angular_velocity_rad_s = p.angular_velocity_rad_s * keep + dw * sigma_w;
        }
    }
}

/// The motion model of a tracker config, by `kind`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum MotionConfig {
    /// [`RandomWalk`].
    RandomWalk(RandomWalk),
    /// [`ConstantVelocity`].
    ConstantVelocity(ConstantVelocity),
}

impl Default for MotionConfig {
    fn default() -> Self {
        MotionConfig::RandomWalk(RandomWalk::default())
    }
}

impl MotionConfig {
    /// The model this config describes.
    pub fn build(&self) -> Box<dyn MotionModel> {
        match *self {
            MotionConfig::RandomWalk(m) => Box::new(m),
            MotionConfig::ConstantVelocity(m) => Box::new(m),
        }
    }

    /// Checks the parameters, naming the first bad key.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let non_negative = |key: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err((
                    format!("motion.{key}"),
                    format!("must be a finite number ≥ 0, got {v}"),
                ))
            }
        };
        match self {
            MotionConfig::RandomWalk(m) => {
                non_negative("translation_sigma_m", m.translation_sigma_m)?;
                non_negative("rotation_sigma_rad", m.rotation_sigma_rad)
            }
            MotionConfig::ConstantVelocity(m) => {
                non_negative("translation_sigma_m", m.translation_sigma_m)?;
                non_negative("rotation_sigma_rad", m.rotation_sigma_rad)?;
                non_negative("linear_velocity_sigma_m_s", m.linear_velocity_sigma_m_s)?;
                non_negative(
                    "angular_velocity_sigma_rad_s",
                    m.angular_velocity_sigma_rad_s,
                )?;
                if !(0.0..=1.0).contains(&m.damping) {
                    return Err((
                        "motion.damping".into(),
                        format!("must be in [0, 1], got {}", m.damping),
                    ));
                }
                Ok(())
            }
        }
    }
}
