//! The phantom's contents: the Blu-tack target, the air pockets and the gel surface's relief.
//! All are drawn once from the seed; rendering only reads them.

use rand::{Rng, RngExt};
use std::f64::consts::PI;

use super::PhantomConfig;

/// A lump on a blob's surface: the boundary bulges by `height` (normalised radius units) in a
/// cap of angular radius `acos(cos_radius)` around `dir`, smoothly fading to zero at the rim.
#[derive(Debug, Clone)]
struct Bump {
    dir: [f64; 3],
    cos_radius: f64,
    height: f64,
}

/// Where a point lies relative to an [`Ellipsoid`]'s boundary.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Region {
    /// Farther outside than the shell half-width that was asked for.
    Outside,
    /// Deeper inside than the shell half-width.
    Interior,
    /// Within the shell: signed distance to the boundary (m, negative inside) and the z
    /// component of the outward normal (the beam runs along z, so it sets specularity).
    Shell { distance: f64, normal_z: f64 },
}

/// A (possibly lumpy) ellipsoid rotated by a yaw about z.
#[derive(Debug, Clone)]
pub(super) struct Ellipsoid {
    /// Centre (m, world).
    pub center: [f64; 3],
    /// Semi-axes before the yaw (m).
    pub semi: [f64; 3],
    cos_yaw: f64,
    sin_yaw: f64,
    bumps: Vec<Bump>,
    /// Smallest and largest normalised boundary radius the bumps allow.
    rho_min: f64,
    rho_max: f64,
}

impl Ellipsoid {
    fn new(center: [f64; 3], semi: [f64; 3], yaw: f64, bumps: Vec<Bump>) -> Self {
        let rho_min = 1.0 + bumps.iter().map(|b| b.height.min(0.0)).sum::<f64>();
        let rho_max = 1.0 + bumps.iter().map(|b| b.height.max(0.0)).sum::<f64>();
        Self { center, semi, cos_yaw: yaw.cos(), sin_yaw: yaw.sin(), bumps, rho_min, rho_max }
    }

    /// Half-extents of a world-axis box that holds the body (m).
    pub fn half_extent(&self) -> [f64; 3] {
        let r = self.semi[0].max(self.semi[1]) * self.rho_max;
        [r, r, self.semi[2] * self.rho_max]
    }

    /// Classifies `p` (world, m) for a body shifted by `offset` (m), with a shell of half-width
    /// `shell` (m) around the boundary.
    #[inline]
    pub fn region(&self, p: [f64; 3], offset: [f64; 3], shell: f64) -> Region {
        let dx = p[0] - self.center[0] - offset[0];
        let dy = p[1] - self.center[1] - offset[1];
        let dz = p[2] - self.center[2] - offset[2];
        let lx = (self.cos_yaw * dx + self.sin_yaw * dy) / self.semi[0];
        let ly = (-self.sin_yaw * dx + self.cos_yaw * dy) / self.semi[1];
        let lz = dz / self.semi[2];
        let rho2 = lx * lx + ly * ly + lz * lz;
        let world = (dx * dx + dy * dy + dz * dz).sqrt();
        // Cheap rejections before the bumps: along a ray from the centre one normalised unit
        // is at least the smallest semi-axis in metres.
        let shell_rho = shell / self.semi[0].min(self.semi[1]).min(self.semi[2]);
        let outer = self.rho_max + shell_rho;
        if rho2 > outer * outer {
            return Region::Outside;
        }
        let inner = self.rho_min - shell_rho;
        if inner > 0.0 && rho2 < inner * inner {
            return Region::Interior;
        }
        let rho = rho2.sqrt();
        if rho < 1e-9 {
            return Region::Interior;
        }
        let n = [lx / rho, ly / rho, lz / rho];
        let mut rho_b = 1.0;
        for b in &self.bumps {
            let c = n[0] * b.dir[0] + n[1] * b.dir[1] + n[2] * b.dir[2];
            if c > b.cos_radius {
                let t = (c - b.cos_radius) / (1.0 - b.cos_radius);
                rho_b += b.height * t * t * (3.0 - 2.0 * t);
            }
        }
        // World distance along the ray from the centre: `world / rho` metres per normalised unit.
        let distance = (rho - rho_b) * world / rho;
        if distance > shell {
            return Region::Outside;
        }
        if distance < -shell {
            return Region::Interior;
        }
        // Outward normal of the underlying ellipsoid (the bumps are gentle), world frame.
        let gx = lx / self.semi[0];
        let gy = ly / self.semi[1];
        let gz = lz / self.semi[2];
        let wx = self.cos_yaw * gx - self.sin_yaw * gy;
        let wy = self.sin_yaw * gx + self.cos_yaw * gy;
        let norm = (wx * wx + wy * wy + gz * gz).sqrt().max(1e-12);
        Region::Shell { distance, normal_z: gz / norm }
    }

    /// Whether `p` is inside the (shifted) body.
    pub fn contains(&self, p: [f64; 3], offset: [f64; 3]) -> bool {
        match self.region(p, offset, 0.0) {
            Region::Interior => true,
            Region::Outside => false,
            Region::Shell { distance, .. } => distance < 0.0,
        }
    }
}

/// Relief of the gel surface under the probe face: where the local gap exceeds the press, the
/// face is not coupled and that beam drops out (light contact). A sum of plane waves, so the
/// gap is a smooth, deterministic function of the world position.
#[derive(Debug, Clone)]
pub(super) struct SurfaceGap {
    /// (kx, ky, phase, amplitude), k in rad/m.
    waves: Vec<[f64; 4]>,
}

impl SurfaceGap {
    fn random(rng: &mut dyn Rng) -> Self {
        let count = 6;
        let amp = (2.0 / count as f64).sqrt(); // sum of cosines with unit variance
        let waves = (0..count)
            .map(|_| {
                let wavelength = rng.random_range(0.004..0.015);
                let angle = rng.random_range(0.0..PI);
                let k = 2.0 * PI / wavelength;
                // Mostly across the aperture (x), so the gaps read as streaks along the beams.
                [k * angle.cos(), 0.3 * k * angle.sin(), rng.random_range(0.0..2.0 * PI), amp]
            })
            .collect();
        Self { waves }
    }

    /// The gap as a fraction in (0, 1) of the light-contact press range.
    pub fn fraction(&self, x: f64, y: f64) -> f64 {
        let f: f64 = self.waves.iter().map(|w| w[3] * (w[0] * x + w[1] * y + w[2]).cos()).sum();
        // A logistic of a unit Gaussian is close to uniform on (0, 1).
        1.0 / (1.0 + (-1.7 * f).exp())
    }
}

/// Everything drawn from the seed.
#[derive(Debug, Clone)]
pub(super) struct Scene {
    pub target: Ellipsoid,
    pub pockets: Vec<Ellipsoid>,
    pub gap: SurfaceGap,
    /// Unit x–y direction the target slips to when pressed too hard from straight above.
    pub slip: [f64; 2],
    /// Centre of the search volume's x–y square (m).
    pub search_center: [f64; 2],
    /// Seeds of the scatterer field and of the electronic noise.
    pub speckle_seed: u32,
    pub noise_seed: u64,
}

impl Scene {
    pub fn random(cfg: &PhantomConfig, rng: &mut dyn Rng) -> Self {
        let [lx, ly, lz] = cfg.container;
        let surface = lz;
        let [a, b, c] = cfg.target_semi_axes;
        let depth = rng.random_range(cfg.target_depth[0]..=cfg.target_depth[1]);
        let center = [rng.random_range(0.3 * lx..=0.7 * lx), rng.random_range(0.3 * ly..=0.7 * ly), surface - depth];
        let yaw = rng.random_range(0.0..PI);
        // Blu-tack is kneaded by hand: a few lumps and dents on the ellipsoid.
        let bumps = (0..4)
            .map(|_| {
                let cz: f64 = rng.random_range(-1.0..1.0);
                let phi = rng.random_range(0.0..2.0 * PI);
                let s = (1.0 - cz * cz).sqrt();
                Bump {
                    dir: [s * phi.cos(), s * phi.sin(), cz],
                    cos_radius: rng.random_range(35.0f64..70.0).to_radians().cos(),
                    height: rng.random_range(-0.08..0.14),
                }
            })
            .collect();
        let target = Ellipsoid::new(center, [a, b, c], yaw, bumps);

        let top_depth = depth - c * target.rho_max;
        let pockets = (0..cfg.air_pockets)
            .map(|_| {
                let r = rng.random_range(0.006..0.025);
                let angle = rng.random_range(0.0..2.0 * PI);
                let semi =
                    [rng.random_range(0.0015..0.004), rng.random_range(0.0015..0.004), rng.random_range(0.001..0.0025)];
                let max_depth = (top_depth - semi[2] - 0.003).max(0.004 + semi[2]);
                let d = rng.random_range(0.003 + semi[2]..=max_depth);
                let x = (center[0] + r * angle.cos()).clamp(0.005, lx - 0.005);
                let y = (center[1] + r * angle.sin()).clamp(0.005, ly - 0.005);
                Ellipsoid::new([x, y, surface - d], semi, rng.random_range(0.0..PI), Vec::new())
            })
            .collect();
        let gap = SurfaceGap::random(rng);
        let slip_angle = rng.random_range(0.0..2.0 * PI);
        let half = 0.5 * SEARCH_SIDE;
        let search_center = [
            (center[0] + rng.random_range(-0.015..=0.015)).clamp(half, lx - half),
            (center[1] + rng.random_range(-0.015..=0.015)).clamp(half, ly - half),
        ];
        Self {
            target,
            pockets,
            gap,
            slip: [slip_angle.cos(), slip_angle.sin()],
            search_center,
            speckle_seed: rng.random(),
            noise_seed: rng.random(),
        }
    }
}

/// Side of the search volume's x–y square (m).
pub(super) const SEARCH_SIDE: f64 = 0.05;
