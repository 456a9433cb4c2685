//! A simulated ultrasound imaging phantom: the paper's scanning set-up (section "Autonomous
//! ultrasound scanning") as an environment that renders B-mode images from probe poses.
//!
//! # What is modelled
//! - **Phantom.** A 200 × 150 × 150 mm (x, y, z; z up, origin at a bottom corner) container of
//!   ultrasound gel, surface at z = 150 mm. The target is a lumpy Blu-tack ellipsoid, semi-axes
//!   15 × 10 × 10 mm, centre 25–60 mm below the surface and in the middle 40 % of x and y, with a
//!   seeded yaw and four seeded lumps/dents (up to +14 % / −8 % of the radius). Its rim is a coherent,
//!   strongly reflecting shell (0.4 mm half-width) whose brightness grows with how squarely the
//!   beam meets it (top and bottom bright, flanks dim); its interior scatters at +10 dB over the
//!   gel and attenuates (−6 dB over 20 mm, two-way), so a mild shadow falls behind it.
//!   [`PhantomConfig::air_pockets`] air pockets (semi-axes 1.5–4 × 1.5–4 × 1–2.5 mm) sit 3 mm below
//!   the surface or deeper, above the target's top and 6–25 mm from its axis; their tops reflect
//!   at saturation and beams that enter them keep 2 % of their amplitude (an acoustic shadow).
//! - **Speckle.** Complex scatterer amplitudes on a world-aligned 3-D grid
//!   ([`PhantomConfig::scatterer_spacing`], 0.25 mm), a hash of the cell and the seed: the same
//!   pose gives the same speckle, nearby poses correlated speckle. The image plane (x–z through
//!   the probe's y) sums the grid's y-layers with a Gaussian elevation profile
//!   ([`PhantomConfig::elevation_thickness`], 1.6 mm FWHM), so speckle decorrelates over 1–2 mm
//!   of y-motion.
//! - **Point-spread function.** Complex-baseband convolution of the scatterers with a Gaussian
//!   pulse envelope (axial FWHM 0.5 mm: about 1.6 wavelengths at 5 MHz in tissue, λ ≈ 0.31 mm)
//!   and a Gaussian beam whose FWHM is 1 mm at the 40 mm focus and grows as
//!   √(1 + ((d − focus) / 15 mm)²) away from it (2.85 mm at the face and at 80 mm).
//! - **Signal chain.** Round-trip attenuation 0.5 dB/cm/MHz × 5 MHz (40 dB at 80 mm), of which
//!   time-gain compensation restores 80 %; electronic noise (−40 dB of the gel's speckle) that
//!   the TGC amplifies with depth; envelope detection; log compression over 50 dB; a trapezoidal
//!   field of view 40 mm wide at the probe face and 70 mm at 80 mm depth (beams fan from a
//!   virtual apex), scan-converted to a 112 × 112 image in [0, 1], row 0 at the probe face and
//!   the 70 mm far width across the columns; pixels outside the trapezoid are 0.
//! - **Contact.** The probe face is at pose z; press = surface − z. Press < 0 (or the probe off
//!   the container): [`Contact::None`], only weak noise. 0–2 mm: [`Contact::Light`]; the gel
//!   surface has a seeded relief of up to 1.8 mm and beams whose patch of face is not yet pressed
//!   into it drop out, so the image shows vertical (beam-aligned) streaks, fewer as the press
//!   grows. 2–10 mm: [`Contact::Firm`], a clear image. Beyond 10 mm: [`Contact::TooHard`]; the
//!   phantom deforms: the target slides 1.5 mm per mm of excess press laterally away from the
//!   probe (fading over ~30 mm of lateral distance), gel clutter rises (background up to +6 dB)
//!   while the target's contrast falls, and noise grows. In every contact state the probe face
//!   sits press metres below the surface, so everything appears shallower by the press.
//!
//! # What is simplified
//! The image plane is the x–z plane at the probe's y, the probe is never tilted, and the
//! structures are evaluated in that plane only (the elevation profile applies to speckle, not
//! to boundaries). Tissue does not compress: it is the probe that moves down, and only the target
//! moves when pressed too hard (air pockets and gel stay put, the target keeps its shape). The
//! pulse is modelled in baseband (no carrier interference), shadows follow straight beams, and
//! there are no reverberations, side lobes or refraction. Sound speed is uniform.
//!
//! # Ground truth
//! [`Frame::quality`] (for evaluation only) = visible fraction × centring × clarity: the area of
//! the displaced target's cross-section in the image plane that lies inside the field of view
//! and is not in an air pocket's shadow, over the target's largest x–z cross-section; times
//! exp(−c² / (2 · (10 mm)²)) for the lateral offset c of that visible part's centroid from the
//! image's centre line; times 0 (no contact), 0.3–0.5 (light, growing with the press), 1 (firm)
//! or 1 / (1 + excess / 5 mm) (too hard).
//!
//! ```
//! use ptrank_envs::{Contact, PhantomConfig, UltrasoundPhantom};
//!
//! let phantom = UltrasoundPhantom::new(&PhantomConfig::default(), 7).unwrap();
//! let [x, y, _] = phantom.target_center();
//! let frame = phantom.render([x, y, phantom.surface_z() - 0.005]);
//! assert_eq!(frame.contact, Contact::Firm);
//! assert_eq!(frame.pixels.len(), 112 * 112);
//! assert!(frame.quality > 0.3);
//! ```

mod imaging;
mod scene;
mod speckle;

use ptrank_core::{Error, Result, rng_from_seed};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use scene::{SEARCH_SIDE, Scene};

/// Settings of an [`UltrasoundPhantom`]. Lengths in metres; `Default` is the paper's set-up as
/// described in the module header.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PhantomConfig {
    /// Container size (x, y, z) in m; the gel fills it, so the surface is at z = `container[2]`.
    pub container: [f64; 3],
    /// Semi-axes of the target ellipsoid (x, y, z before its yaw) in m.
    pub target_semi_axes: [f64; 3],
    /// Range of the target centre's depth below the surface (m), drawn uniformly.
    pub target_depth: [f64; 2],
    /// Number of air pockets.
    pub air_pockets: usize,
    /// Output image side in pixels (the image is `image_size × image_size`).
    pub image_size: usize,
    /// Imaging depth below the probe face (m).
    pub depth: f64,
    /// Width of the field of view at the probe face (m).
    pub aperture: f64,
    /// Width of the field of view at the imaging depth (m); also the image's lateral span.
    pub far_width: f64,
    /// Depth of the transmit focus below the probe face (m).
    pub focus_depth: f64,
    /// Centre frequency (MHz); sets the attenuation.
    pub centre_frequency_mhz: f64,
    /// Axial resolution: FWHM of the pulse envelope (m).
    pub axial_resolution: f64,
    /// Lateral resolution: FWHM of the beam at the focus (m).
    pub lateral_resolution: f64,
    /// Distance from the focus (m) at which the beam's FWHM has grown by √2.
    pub rayleigh_range: f64,
    /// FWHM of the elevation (slice) profile (m).
    pub elevation_thickness: f64,
    /// Spacing of the scatterer grid (m), the same along x, y and z.
    pub scatterer_spacing: f64,
    /// Attenuation (dB / cm / MHz, one way).
    pub attenuation_db_cm_mhz: f64,
    /// Fraction of the round-trip attenuation that time-gain compensation restores, in [0, 1].
    pub tgc: f64,
    /// Dynamic range of the log compression (dB): the brightest `dynamic_range_db` map to [0, 1].
    pub dynamic_range_db: f64,
    /// Electronic noise: RMS amplitude relative to the gel's speckle RMS at the face, before TGC.
    pub noise: f64,
    /// Press depth (m) up to which contact is light.
    pub light_contact: f64,
    /// Press depth (m) beyond which contact is too hard.
    pub firm_limit: f64,
}

impl Default for PhantomConfig {
    fn default() -> Self {
        Self {
            container: [0.200, 0.150, 0.150],
            target_semi_axes: [0.015, 0.010, 0.010],
            target_depth: [0.025, 0.060],
            air_pockets: 3,
            image_size: 112,
            depth: 0.08,
            aperture: 0.04,
            far_width: 0.07,
            focus_depth: 0.04,
            centre_frequency_mhz: 5.0,
            axial_resolution: 0.0005,
            lateral_resolution: 0.001,
            rayleigh_range: 0.015,
            elevation_thickness: 0.0016,
            scatterer_spacing: 0.00025,
            attenuation_db_cm_mhz: 0.5,
            tgc: 0.8,
            dynamic_range_db: 50.0,
            noise: 0.01,
            light_contact: 0.002,
            firm_limit: 0.010,
        }
    }
}

fn check(ok: bool, what: impl FnOnce() -> String) -> Result<()> {
    if ok { Ok(()) } else { Err(Error::InvalidConfig(what())) }
}

impl PhantomConfig {
    /// Checks every field; [`UltrasoundPhantom::new`] calls it first.
    pub fn validate(&self) -> Result<()> {
        let positive =
            |name: &str, v: f64| check(v.is_finite() && v > 0.0, || format!("{name} must be positive, got {v}"));
        for (i, &v) in self.container.iter().enumerate() {
            positive(&format!("container[{i}]"), v)?;
        }
        for (i, &v) in self.target_semi_axes.iter().enumerate() {
            positive(&format!("target_semi_axes[{i}]"), v)?;
        }
        for (name, v) in [
            ("depth", self.depth),
            ("aperture", self.aperture),
            ("far_width", self.far_width),
            ("focus_depth", self.focus_depth),
            ("centre_frequency_mhz", self.centre_frequency_mhz),
            ("axial_resolution", self.axial_resolution),
            ("lateral_resolution", self.lateral_resolution),
            ("rayleigh_range", self.rayleigh_range),
            ("elevation_thickness", self.elevation_thickness),
            ("scatterer_spacing", self.scatterer_spacing),
            ("dynamic_range_db", self.dynamic_range_db),
            ("light_contact", self.light_contact),
            ("firm_limit", self.firm_limit),
        ] {
            positive(name, v)?;
        }
        let [lx, ly, lz] = self.container;
        check((0.05..=2.0).contains(&lx) && (0.05..=2.0).contains(&ly) && (0.05..=2.0).contains(&lz), || {
            format!("container sides must be 0.05–2 m, got {:?}", self.container)
        })?;
        let [a, b, c] = self.target_semi_axes;
        // The target centre is drawn in the middle 40 % of x and y; lumps add up to 56 %.
        check(1.6 * a.max(b) < 0.3 * lx.min(ly), || {
            format!("target semi-axes {:?} do not fit the container {:?}", self.target_semi_axes, self.container)
        })?;
        let [d0, d1] = self.target_depth;
        check(d0.is_finite() && d1.is_finite() && d0 <= d1, || {
            format!("target_depth must be [min, max], got {d0}, {d1}")
        })?;
        check(d0 >= 1.6 * c + 0.004, || format!("target_depth[0] = {d0} puts the target's top above the surface"))?;
        check(d1 + 1.6 * c < lz, || format!("target_depth[1] = {d1} puts the target through the container's floor"))?;
        check(self.air_pockets <= 32, || format!("air_pockets must be at most 32, got {}", self.air_pockets))?;
        check((8..=1024).contains(&self.image_size), || format!("image_size must be 8–1024, got {}", self.image_size))?;
        check(self.far_width >= self.aperture, || {
            format!("far_width {} must be at least the aperture {}", self.far_width, self.aperture)
        })?;
        let h = self.scatterer_spacing;
        check((5e-5..=1e-3).contains(&h), || format!("scatterer_spacing must be 0.05–1 mm, got {h}"))?;
        check(h <= self.axial_resolution / 1.5 && h <= self.lateral_resolution / 1.5, || {
            format!("scatterer_spacing {h} must be at most 2/3 of the axial and lateral resolutions")
        })?;
        check(self.elevation_thickness >= 2.0 * h && self.elevation_thickness <= 0.02, || {
            format!("elevation_thickness must be 2 scatterer spacings to 20 mm, got {}", self.elevation_thickness)
        })?;
        // The per-frame grid is (far width + PSF margins) × (depth + margins) cells.
        let cells = (self.far_width / h + 64.0) * (self.depth / h + 64.0);
        check(cells <= 4.0e6, || {
            format!("depth × far_width at this scatterer_spacing needs {cells:.0} cells (max 4e6)")
        })?;
        check((0.0..=1.0).contains(&self.tgc), || format!("tgc must be in [0, 1], got {}", self.tgc))?;
        check(self.attenuation_db_cm_mhz.is_finite() && self.attenuation_db_cm_mhz >= 0.0, || {
            format!("attenuation_db_cm_mhz must be ≥ 0, got {}", self.attenuation_db_cm_mhz)
        })?;
        check(self.dynamic_range_db <= 120.0, || {
            format!("dynamic_range_db must be ≤ 120, got {}", self.dynamic_range_db)
        })?;
        check(self.noise.is_finite() && self.noise >= 0.0, || format!("noise must be ≥ 0, got {}", self.noise))?;
        check(self.firm_limit > self.light_contact, || {
            format!("firm_limit {} must exceed light_contact {}", self.firm_limit, self.light_contact)
        })?;
        Ok(())
    }
}

/// How the probe touches the phantom.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Contact {
    /// Above the surface (or off the container): no image.
    None,
    /// Pressed less than [`PhantomConfig::light_contact`]: partial dropout.
    Light,
    /// Pressed up to [`PhantomConfig::firm_limit`]: a clear image.
    Firm,
    /// Pressed deeper: the phantom deforms and the target moves.
    TooHard,
}

/// One rendered B-mode image.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// `image_size²` grey levels in [0, 1], row-major, row 0 at the probe face.
    pub pixels: Vec<f32>,
    /// Ground-truth image quality in [0, 1] (see the module header) — for evaluation only.
    pub quality: f64,
    /// The contact state of the pose.
    pub contact: Contact,
}

/// The phantom; see the module header. Immutable once built, so it renders from many threads.
#[derive(Debug, Clone)]
pub struct UltrasoundPhantom {
    config: PhantomConfig,
    scene: Scene,
    /// Largest x–z cross-section of the target, in scatterer-grid cells.
    max_section_cells: f64,
    /// Pulse envelope taps (axial), Σ w² = 1.
    axial_kernel: Vec<f32>,
}

impl UltrasoundPhantom {
    /// Builds the phantom drawn from `seed` (target pose and shape, air pockets, surface relief,
    /// scatterers, search volume).
    pub fn new(config: &PhantomConfig, seed: u64) -> Result<Self> {
        config.validate()?;
        let scene = Scene::random(config, &mut rng_from_seed(seed));
        let max_section_cells = imaging::largest_section_cells(&scene.target, config.scatterer_spacing);
        let axial_kernel =
            imaging::gaussian_kernel(config.axial_resolution / FWHM_PER_SIGMA / config.scatterer_spacing);
        Ok(Self { config: config.clone(), scene, max_section_cells, axial_kernel })
    }

    /// The settings it was built with.
    pub fn config(&self) -> &PhantomConfig {
        &self.config
    }

    /// Height of the gel surface (m).
    pub fn surface_z(&self) -> f64 {
        self.config.container[2]
    }

    /// Centre of the undeformed target (m).
    pub fn target_center(&self) -> [f64; 3] {
        self.scene.target.center
    }

    /// Centre of the target as a probe at `pose` sees it: [`Self::target_center`] plus the
    /// slide a too-hard press causes (m).
    pub fn target_center_at(&self, pose: [f64; 3]) -> [f64; 3] {
        let o = imaging::target_offset(self, pose);
        let c = self.scene.target.center;
        [c[0] + o[0], c[1] + o[1], c[2] + o[2]]
    }

    /// Centres of the air pockets (m).
    pub fn air_pocket_centers(&self) -> Vec<[f64; 3]> {
        self.scene.pockets.iter().map(|p| p.center).collect()
    }

    /// The box (min, max corners, m) a scanning policy searches: 50 × 50 mm in x–y holding the
    /// target's x–y at a seeded offset of up to 15 mm from the box centre, and z from 15 mm above
    /// the surface to 15 mm below it (no contact through too hard).
    pub fn search_volume(&self) -> ([f64; 3], [f64; 3]) {
        let [cx, cy] = self.scene.search_center;
        let h = 0.5 * SEARCH_SIDE;
        let s = self.surface_z();
        ([cx - h, cy - h, s - 0.015], [cx + h, cy + h, s + 0.015])
    }

    /// The contact state of a probe at `pose` (x, y, z of the face centre, m).
    pub fn contact(&self, pose: [f64; 3]) -> Contact {
        imaging::contact(&self.config, pose)
    }

    /// Renders the B-mode image seen from `pose` (x, y, z of the probe face's centre, m; the
    /// image plane is the x–z plane through y). Deterministic: the same pose gives the same
    /// pixels, bit for bit.
    pub fn render(&self, pose: [f64; 3]) -> Frame {
        imaging::render(self, pose)
    }

    /// [`Self::render`] for many poses, in parallel (rayon); results in the poses' order.
    pub fn render_batch(&self, poses: &[[f64; 3]]) -> Vec<Frame> {
        poses.par_iter().map(|&p| self.render(p)).collect()
    }
}

/// FWHM of a Gaussian over its standard deviation, 2√(2 ln 2).
const FWHM_PER_SIGMA: f64 = 2.354_820_045;
