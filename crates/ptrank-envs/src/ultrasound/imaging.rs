//! The imaging pipeline: contact, beam transmission (shadows, dropout), scatterers × echogenicity
//! on a world-aligned grid, PSF convolution, envelope, scan conversion, attenuation and TGC,
//! noise and log compression; plus the ground-truth quality.

use super::scene::{Ellipsoid, Region};
use super::speckle::{ScattererField, mix32, unit};
use super::{Contact, FWHM_PER_SIGMA, Frame, PhantomConfig, UltrasoundPhantom};

/// Beams across the trapezoid for the transmission map (shadows and dropout).
const BEAMS: usize = 128;
/// Speckle amplitude of the gel (the unit of every other amplitude).
const GEL: f32 = 1.0;
/// Speckle amplitude of the target's interior: +10 dB over the gel.
const TARGET_INTERIOR: f32 = 3.2;
/// Coherent amplitude per cell of the target's rim where the beam meets it squarely.
const TARGET_RIM: f32 = 10.0;
/// Coherent amplitude per cell of an air pocket's boundary (saturates the display).
const POCKET_RIM: f32 = 8.0;
/// Half-width of the reflecting shells (m).
const RIM_HALF_WIDTH: f64 = 0.0004;
/// Amplitude a beam keeps after entering an air pocket.
const POCKET_TRANSMISSION: f32 = 0.02;
/// Two-way amplitude loss inside the target: ln(0.5) over 20 mm (nepers per m).
const TARGET_LOSS_PER_M: f64 = -34.657;
/// Where the gel's mean speckle intensity sits below the display's white level (dB).
const DISPLAY_REF_DB: f64 = 34.0;
/// Target shift per metre of press beyond the firm limit.
const SHIFT_PER_PRESS: f64 = 1.5;
/// Lateral probe–target distance (m) over which a hard press stops moving the target.
const SHIFT_FALLOFF: f64 = 0.03;
/// Blend of the seeded slip direction into "away from the probe" (m), so a press from straight
/// above still moves the target.
const SLIP_BLEND: f64 = 0.003;
/// Excess press (m) at which the too-hard degradation is complete.
const DEGRADE_FULL: f64 = 0.01;
/// Width of the centring term of the quality (m).
const CENTRING_SIGMA: f64 = 0.01;

/// The contact state of a probe face centred at `pose`.
pub(super) fn contact(cfg: &PhantomConfig, pose: [f64; 3]) -> Contact {
    let [x, y, z] = pose;
    let [lx, ly, lz] = cfg.container;
    // (`contains` is false for NaN.)
    let over_phantom = (0.0..=lx).contains(&x) && (0.0..=ly).contains(&y) && z.is_finite();
    if !over_phantom {
        return Contact::None;
    }
    let press = lz - z;
    if press < 0.0 {
        Contact::None
    } else if press < cfg.light_contact {
        Contact::Light
    } else if press <= cfg.firm_limit {
        Contact::Firm
    } else {
        Contact::TooHard
    }
}

/// Taps of a Gaussian of standard deviation `sigma` (in samples) out to 3σ, with Σ w² = 1 so
/// that convolving unit-variance speckle keeps unit variance.
pub(super) fn gaussian_kernel(sigma: f64) -> Vec<f32> {
    let radius = (3.0 * sigma).ceil().max(1.0) as i64;
    let w: Vec<f64> = (-radius..=radius).map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp()).collect();
    let norm = w.iter().map(|v| v * v).sum::<f64>().sqrt();
    w.iter().map(|v| (v / norm) as f32).collect()
}

/// The target's largest cross-section by an x–z plane, counted in cells of side `h` (the unit
/// [`render`] counts visible cells in).
pub(super) fn largest_section_cells(target: &Ellipsoid, h: f64) -> f64 {
    let ext = target.half_extent();
    let c = target.center;
    let (nx, ny, nz) = ((ext[0] / h).ceil() as i64, (ext[1] / h).ceil() as i64, (ext[2] / h).ceil() as i64);
    let mut best = 0usize;
    for jy in (-ny..=ny).step_by(2) {
        let y = c[1] + jy as f64 * h;
        let mut count = 0;
        for jz in -nz..=nz {
            for jx in -nx..=nx {
                let p = [c[0] + (jx as f64 + 0.5) * h, y, c[2] + (jz as f64 + 0.5) * h];
                count += usize::from(target.contains(p, [0.0; 3]));
            }
        }
        best = best.max(count);
    }
    best.max(1) as f64
}

/// The probe's imaging geometry for one pose.
struct Probe<'a> {
    cfg: &'a PhantomConfig,
    x: f64,
    y: f64,
    z: f64,
}

impl Probe<'_> {
    /// Width of the field of view at depth `d` below the face (beams fan from a virtual apex).
    fn width(&self, d: f64) -> f64 {
        let c = self.cfg;
        c.aperture + (c.far_width - c.aperture) * d.clamp(0.0, c.depth) / c.depth
    }

    /// Lateral beam standard deviation (m) at depth `d`.
    fn beam_sigma(&self, d: f64) -> f64 {
        let c = self.cfg;
        let t = (d.clamp(0.0, c.depth) - c.focus_depth) / c.rayleigh_range;
        c.lateral_resolution / FWHM_PER_SIGMA * (1.0 + t * t).sqrt()
    }

    /// Round-trip attenuation at depth `d` (dB).
    fn loss_db(&self, d: f64) -> f64 {
        2.0 * self.cfg.attenuation_db_cm_mhz * self.cfg.centre_frequency_mhz * d.max(0.0) * 100.0
    }
}

/// Linear interpolation across the beams of one transmission-map row at lateral fraction `s`
/// (−½ at the left edge of the trapezoid, +½ at the right).
#[inline]
fn beam_lookup(row: &[f32], s: f64) -> f32 {
    let f = ((s + 0.5) * (BEAMS - 1) as f64).clamp(0.0, (BEAMS - 1) as f64);
    let i = (f as usize).min(BEAMS - 2);
    let t = (f - i as f64) as f32;
    row[i] + (row[i + 1] - row[i]) * t
}

#[inline]
fn smoothstep(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Rim brightness profile across a shell: 1 on the boundary, 0 at ± the half-width.
#[inline]
fn rim_profile(distance: f64) -> f32 {
    let t = distance / RIM_HALF_WIDTH;
    let v = (1.0 - t * t).max(0.0);
    (v * v) as f32
}

/// Envelope intensity on the world-aligned grid around the field of view, plus the quality's
/// raw counts.
struct Echo {
    /// World cell index of column 0 and of row 0 (rows run downwards).
    ix0: i32,
    iz_top: i32,
    cols: usize,
    rows: usize,
    intensity: Vec<f32>,
    visible_cells: f64,
    visible_lateral_sum: f64,
}

impl Echo {
    /// Bilinear intensity at fractional row `fk`, column `fc`; zero off the grid.
    #[inline]
    fn sample(&self, fk: f64, fc: f64) -> f32 {
        if !(fk >= 0.0 && fc >= 0.0) {
            return 0.0;
        }
        let (k, c) = (fk as usize, fc as usize);
        if k + 1 >= self.rows || c + 1 >= self.cols {
            return 0.0;
        }
        let (tk, tc) = ((fk - k as f64) as f32, (fc - c as f64) as f32);
        let i = k * self.cols + c;
        let top = self.intensity[i] + (self.intensity[i + 1] - self.intensity[i]) * tc;
        let bottom =
            self.intensity[i + self.cols] + (self.intensity[i + self.cols + 1] - self.intensity[i + self.cols]) * tc;
        top + (bottom - top) * tk
    }
}

/// Grid columns within `lo..=hi` whose x lies within `center ± half` (m).
fn col_range(center: f64, half: f64, h: f64, ix0: i32, lo: usize, hi: usize) -> std::ops::Range<usize> {
    let a = (((center - half) / h).floor() as i64 - i64::from(ix0)).max(lo as i64);
    let b = (((center + half) / h).ceil() as i64 - i64::from(ix0)).min(hi as i64);
    a as usize..(b + 1).max(a) as usize
}

/// Where the too-hard press has pushed the target (m).
pub(super) fn target_offset(ph: &UltrasoundPhantom, pose: [f64; 3]) -> [f64; 3] {
    let excess = ph.config.container[2] - pose[2] - ph.config.firm_limit;
    if contact(&ph.config, pose) != Contact::TooHard {
        return [0.0; 3];
    }
    let c = ph.scene.target.center;
    let (rx, ry) = (c[0] - pose[0], c[1] - pose[1]);
    let (dx, dy) = (rx + SLIP_BLEND * ph.scene.slip[0], ry + SLIP_BLEND * ph.scene.slip[1]);
    let norm = (dx * dx + dy * dy).sqrt().max(1e-12);
    let m = SHIFT_PER_PRESS * excess * (-(rx * rx + ry * ry) / (2.0 * SHIFT_FALLOFF * SHIFT_FALLOFF)).exp();
    [m * dx / norm, m * dy / norm, 0.0]
}

/// Renders one frame; see [`UltrasoundPhantom::render`].
pub(super) fn render(ph: &UltrasoundPhantom, pose: [f64; 3]) -> Frame {
    let cfg = &ph.config;
    let contact = contact(cfg, pose);
    // A face pressed below the container's floor images nothing but the empty space under it,
    // whatever the depth; the clamp keeps the grid's integer indices small.
    let probe = Probe { cfg, x: pose[0], y: pose[1], z: pose[2].max(-2.0 * cfg.depth) };
    let press = cfg.container[2] - probe.z;
    let excess = (press - cfg.firm_limit).max(0.0);
    let degrade = (excess / DEGRADE_FULL).min(1.0);
    let echo = (contact != Contact::None).then(|| simulate(ph, &probe, press, degrade));

    let pixels = scan_convert(&probe, echo.as_ref(), degrade, noise_key(ph.scene.noise_seed, pose));
    let quality = match &echo {
        Some(e) if e.visible_cells > 0.0 => {
            let visible = (e.visible_cells / ph.max_section_cells).min(1.0);
            let offset = e.visible_lateral_sum / e.visible_cells;
            let centring = (-offset * offset / (2.0 * CENTRING_SIGMA * CENTRING_SIGMA)).exp();
            let clarity = match contact {
                Contact::None => 0.0,
                Contact::Light => 0.3 + 0.2 * (press / cfg.light_contact).clamp(0.0, 1.0),
                Contact::Firm => 1.0,
                Contact::TooHard => 1.0 / (1.0 + excess / 0.005),
            };
            (visible * centring * clarity).clamp(0.0, 1.0)
        }
        _ => 0.0,
    };
    Frame { pixels, quality, contact }
}

/// A key for the electronic noise of one pose: the phantom's noise seed and the pose's bits.
fn noise_key(seed: u64, pose: [f64; 3]) -> u32 {
    let mut h = seed;
    for v in pose {
        // splitmix64's finaliser
        h ^= v.to_bits();
        h = (h ^ (h >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        h = (h ^ (h >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        h ^= h >> 31;
    }
    (h ^ (h >> 32)) as u32
}

/// Scatterers × echogenicity × transmission on the grid, convolved with the PSF, as intensity.
fn simulate(ph: &UltrasoundPhantom, probe: &Probe, press: f64, degrade: f64) -> Echo {
    let cfg = probe.cfg;
    let h = cfg.scatterer_spacing;
    let [lx, _, _] = cfg.container;
    let ka = (ph.axial_kernel.len() / 2) as i32;
    let sigma_max = probe.beam_sigma(0.0).max(probe.beam_sigma(cfg.depth));
    let margin = (3.0 * sigma_max / h).ceil() as i32 + 2;
    let ix0 = (((probe.x - 0.5 * cfg.far_width) / h).floor() as i32) - margin;
    let ix1 = (((probe.x + 0.5 * cfg.far_width) / h).ceil() as i32) + margin;
    let iz_top = ((probe.z / h).ceil() as i32) + ka + 1;
    let iz_bot = (((probe.z - cfg.depth) / h).floor() as i32) - ka - 1;
    let cols = (ix1 - ix0 + 1) as usize;
    let rows = (iz_top - iz_bot + 1) as usize;
    let depth_of = |k: usize| probe.z - f64::from(iz_top - k as i32) * h;
    // Columns each row needs: its stretch of the trapezoid plus the lateral PSF's reach.
    let spans: Vec<(usize, usize)> = (0..rows)
        .map(|k| {
            let half = 0.5 * probe.width(depth_of(k));
            let lo = (((probe.x - half) / h).floor() as i32 - margin - ix0).max(0) as usize;
            let hi = (((probe.x + half) / h).ceil() as i32 + margin - ix0).min(cols as i32 - 1) as usize;
            (lo, hi)
        })
        .collect();

    let offset = target_offset(ph, [probe.x, probe.y, probe.z]);
    let (t_all, t_air, lossy_rows) = transmission(ph, probe, press, offset, rows, &depth_of, h, iz_top);

    // Elevation profile: truncated Gaussian over the y-layers within ±2σ, Σ g² = 1.
    let sigma_e = cfg.elevation_thickness / FWHM_PER_SIGMA;
    let iy_lo = ((probe.y - 2.0 * sigma_e) / h).ceil() as i32;
    let iy_hi = ((probe.y + 2.0 * sigma_e) / h).floor() as i32;
    let mut layers: Vec<(i32, f32)> = (iy_lo..=iy_hi)
        .map(|iy| {
            let r = (f64::from(iy) * h - probe.y) / sigma_e;
            (iy, ((-0.5 * r * r).exp() - (-2.0f64).exp()).max(0.0))
        })
        .map(|(iy, w)| (iy, w as f32))
        .collect();
    let norm = layers.iter().map(|(_, w)| w * w).sum::<f32>().sqrt().max(f32::MIN_POSITIVE);
    layers.iter_mut().for_each(|(_, w)| *w /= norm);
    let weight_sum: f32 = layers.iter().map(|(_, w)| w).sum();

    let field = ScattererField::new(ph.scene.speckle_seed);
    let target = &ph.scene.target;
    let text = target.half_extent();
    let tc = [target.center[0] + offset[0], target.center[1] + offset[1], target.center[2] + offset[2]];
    let target_in_plane = (probe.y - tc[1]).abs() <= text[1] + RIM_HALF_WIDTH;
    let gel = GEL * (1.0 + degrade as f32);
    let target_gain = 1.0 - 0.4 * degrade as f32;
    let col_x = |c: usize| f64::from(ix0 + c as i32) * h;
    let container_cols = (((-f64::from(ix0)).max(0.0)) as usize, ((lx / h).floor() as i32 - ix0).max(-1));

    let mut re = vec![0f32; rows * cols];
    let mut im = vec![0f32; rows * cols];
    let mut e_row = vec![0f32; cols];
    let mut coh_row = vec![0f32; cols];
    let (mut visible_cells, mut visible_lateral_sum) = (0.0, 0.0);
    for k in 0..rows {
        let d = depth_of(k);
        if d < 0.0 {
            continue; // above the probe face
        }
        let iz = iz_top - k as i32;
        let z = f64::from(iz) * h;
        if z < 0.0 {
            continue; // below the container's floor
        }
        let (lo, hi) = spans[k];
        let row_re = &mut re[k * cols + lo..=k * cols + hi];
        let row_im = &mut im[k * cols + lo..=k * cols + hi];
        for &(iy, w) in &layers {
            field.accumulate(field.row_key(iy, iz), ix0 + lo as i32, w, row_re, row_im);
        }
        // Echogenicity: gel inside the container, nothing outside.
        for (c, e) in e_row.iter_mut().enumerate().take(hi + 1).skip(lo) {
            *e = if c >= container_cols.0 && (c as i32) <= container_cols.1 { gel } else { 0.0 };
        }
        coh_row[lo..=hi].fill(0.0);
        let half = 0.5 * probe.width(d);
        let in_fov_depth = d <= cfg.depth;
        let air_row = &t_air[k * BEAMS..(k + 1) * BEAMS];
        if target_in_plane && (z - tc[2]).abs() <= text[2] + RIM_HALF_WIDTH {
            for c in col_range(tc[0], text[0] + RIM_HALF_WIDTH, h, ix0, lo, hi) {
                let x = col_x(c);
                let inside = match target.region([x, probe.y, z], offset, RIM_HALF_WIDTH) {
                    Region::Outside => false,
                    Region::Interior => true,
                    Region::Shell { distance, normal_z } => {
                        let specular = 0.3 + 0.7 * (normal_z * normal_z) as f32;
                        coh_row[c] = TARGET_RIM * target_gain * rim_profile(distance) * specular;
                        distance < 0.0
                    }
                };
                if inside {
                    e_row[c] = TARGET_INTERIOR * target_gain;
                    let u = x - probe.x;
                    if in_fov_depth && u.abs() <= half && beam_lookup(air_row, u / (2.0 * half)) >= 0.5 {
                        visible_cells += 1.0;
                        visible_lateral_sum += u;
                    }
                }
            }
        }
        for pocket in &ph.scene.pockets {
            let ext = pocket.half_extent();
            if (probe.y - pocket.center[1]).abs() > ext[1] + RIM_HALF_WIDTH
                || (z - pocket.center[2]).abs() > ext[2] + RIM_HALF_WIDTH
            {
                continue;
            }
            for c in col_range(pocket.center[0], ext[0] + RIM_HALF_WIDTH, h, ix0, lo, hi) {
                match pocket.region([col_x(c), probe.y, z], [0.0; 3], RIM_HALF_WIDTH) {
                    Region::Outside => {}
                    Region::Interior => e_row[c] = 0.0,
                    Region::Shell { distance, .. } => {
                        coh_row[c] = coh_row[c].max(POCKET_RIM * rim_profile(distance));
                        if distance < 0.0 {
                            e_row[c] = 0.0;
                        }
                    }
                }
            }
        }
        let all_row = &t_all[k * BEAMS..(k + 1) * BEAMS];
        for c in lo..=hi {
            let t = if lossy_rows[k] { beam_lookup(all_row, (col_x(c) - probe.x) / (2.0 * half)) } else { 1.0 };
            let s_re = ScattererField::finish(row_re[c - lo], weight_sum);
            let s_im = ScattererField::finish(row_im[c - lo], weight_sum);
            // The rim is a coherent reflector with a little texture from the scatterers.
            row_re[c - lo] = t * (e_row[c] * s_re + coh_row[c] * (1.0 + 0.3 * s_re));
            row_im[c - lo] = t * e_row[c] * s_im;
        }
    }

    let intensity = convolve(ph, probe, &re, &im, rows, cols, &spans, margin as usize, &depth_of);
    Echo { ix0, iz_top, cols, rows, intensity, visible_cells, visible_lateral_sum }
}

/// Per grid row and beam: the two-way amplitude transmission through air pockets, the target
/// and (light contact) the face's coupling; the same through air pockets alone (for the
/// quality); and whether a row has any loss at all.
#[allow(clippy::too_many_arguments)]
fn transmission(
    ph: &UltrasoundPhantom,
    probe: &Probe,
    press: f64,
    offset: [f64; 3],
    rows: usize,
    depth_of: &dyn Fn(usize) -> f64,
    h: f64,
    iz_top: i32,
) -> (Vec<f32>, Vec<f32>, Vec<bool>) {
    let cfg = probe.cfg;
    let beam_s = |b: usize| b as f64 / (BEAMS - 1) as f64 - 0.5;
    // Coupling of each beam's patch of face: pressed past the local gap of the surface relief.
    let coupling: Vec<f32> = (0..BEAMS)
        .map(|b| {
            let x = probe.x + beam_s(b) * cfg.aperture;
            if !(0.0..=cfg.container[0]).contains(&x) {
                return 0.0;
            }
            if press >= cfg.light_contact {
                return 1.0;
            }
            let gap = 0.9 * cfg.light_contact * ph.scene.gap.fraction(x, probe.y);
            let c = smoothstep((press - gap) / (0.1 * cfg.light_contact));
            (c * c) as f32
        })
        .collect();
    let coupled = coupling.iter().all(|&c| c == 1.0);

    let target = &ph.scene.target;
    let text = target.half_extent();
    let (tx, tz) = (target.center[0] + offset[0], target.center[2] + offset[2]);
    let target_in_plane = (probe.y - target.center[1] - offset[1]).abs() <= text[1];
    let step = (TARGET_LOSS_PER_M * h).exp() as f32;
    let mut air = [1f32; BEAMS];
    let mut tissue = [1f32; BEAMS];
    let mut in_pocket = [false; BEAMS];
    let mut blocked = [false; BEAMS];
    let mut t_all = vec![1f32; rows * BEAMS];
    let mut t_air = vec![1f32; rows * BEAMS];
    let mut lossy = vec![false; rows];
    let mut any_loss = !coupled;
    for k in 0..rows {
        // Row k sees what the beams carry down to it; what it blocks shadows the rows below.
        lossy[k] = any_loss;
        if any_loss {
            let (row_air, row_all) = (&mut t_air[k * BEAMS..(k + 1) * BEAMS], &mut t_all[k * BEAMS..(k + 1) * BEAMS]);
            for b in 0..BEAMS {
                row_air[b] = air[b];
                row_all[b] = air[b] * tissue[b] * coupling[b];
            }
        }
        let d = depth_of(k);
        let z = f64::from(iz_top - k as i32) * h;
        if d >= 0.0 {
            let w = probe.width(d);
            blocked.fill(false);
            for pocket in &ph.scene.pockets {
                let ext = pocket.half_extent();
                if (probe.y - pocket.center[1]).abs() > ext[1] || (z - pocket.center[2]).abs() > ext[2] {
                    continue;
                }
                for (b, blk) in blocked.iter_mut().enumerate() {
                    let x = probe.x + beam_s(b) * w;
                    if (x - pocket.center[0]).abs() <= ext[0] {
                        *blk |= pocket.contains([x, probe.y, z], [0.0; 3]);
                    }
                }
            }
            for ((a, inside), &now) in air.iter_mut().zip(in_pocket.iter_mut()).zip(&blocked) {
                if now && !*inside {
                    *a *= POCKET_TRANSMISSION;
                    any_loss = true;
                }
                *inside = now;
            }
            if target_in_plane && (z - tz).abs() <= text[2] {
                for (b, t) in tissue.iter_mut().enumerate() {
                    let x = probe.x + beam_s(b) * w;
                    if (x - tx).abs() <= text[0] && target.contains([x, probe.y, z], offset) {
                        *t *= step;
                        any_loss = true;
                    }
                }
            }
        }
    }
    (t_all, t_air, lossy)
}

/// Axial then lateral (depth-dependent) PSF convolution of the complex field; returns |·|².
#[allow(clippy::too_many_arguments)]
fn convolve(
    ph: &UltrasoundPhantom,
    probe: &Probe,
    re: &[f32],
    im: &[f32],
    rows: usize,
    cols: usize,
    spans: &[(usize, usize)],
    margin: usize,
    depth_of: &dyn Fn(usize) -> f64,
) -> Vec<f32> {
    let h = probe.cfg.scatterer_spacing;
    let ak = &ph.axial_kernel;
    let ka = ak.len() / 2;
    let mut intensity = vec![0f32; rows * cols];
    let mut a_re = vec![0f32; cols];
    let mut a_im = vec![0f32; cols];
    let mut l_re = vec![0f32; cols];
    let mut l_im = vec![0f32; cols];
    for k in 0..rows {
        let (lo, hi) = spans[k];
        a_re[lo..=hi].fill(0.0);
        a_im[lo..=hi].fill(0.0);
        for (t, &w) in ak.iter().enumerate() {
            let Some(src) = (k + t).checked_sub(ka).filter(|&s| s < rows) else { continue };
            let (src_re, src_im) = (&re[src * cols + lo..=src * cols + hi], &im[src * cols + lo..=src * cols + hi]);
            for ((a, &s), (b, &q)) in a_re[lo..=hi].iter_mut().zip(src_re).zip(a_im[lo..=hi].iter_mut().zip(src_im)) {
                *a += w * s;
                *b += w * q;
            }
        }
        let lk = gaussian_kernel(probe.beam_sigma(depth_of(k)) / h);
        let r = lk.len() / 2;
        // Output columns: the trapezoid's stretch of this row (the span less the margin) ± 1.
        let out_lo = (lo + margin).saturating_sub(1).max(r);
        let out_hi = (hi + 1).saturating_sub(margin).min(cols - 1 - r);
        if out_lo > out_hi {
            continue;
        }
        l_re[out_lo..=out_hi].fill(0.0);
        l_im[out_lo..=out_hi].fill(0.0);
        for (t, &w) in lk.iter().enumerate() {
            let s0 = out_lo + t - r;
            let n = out_hi - out_lo + 1;
            for ((a, &s), (b, &q)) in l_re[out_lo..=out_hi]
                .iter_mut()
                .zip(&a_re[s0..s0 + n])
                .zip(l_im[out_lo..=out_hi].iter_mut().zip(&a_im[s0..s0 + n]))
            {
                *a += w * s;
                *b += w * q;
            }
        }
        for c in out_lo..=out_hi {
            intensity[k * cols + c] = l_re[c] * l_re[c] + l_im[c] * l_im[c];
        }
    }
    intensity
}

/// Samples the echo into the display: trapezoid mask, attenuation with TGC, noise, log
/// compression. Without an echo (no contact) only the noise remains.
fn scan_convert(probe: &Probe, echo: Option<&Echo>, degrade: f64, key: u32) -> Vec<f32> {
    let cfg = probe.cfg;
    let n = cfg.image_size;
    let h = cfg.scatterer_spacing;
    let pixel_h = cfg.depth / n as f64;
    // Three taps across a pixel's height stand in for the scan converter's area averaging.
    let dk = pixel_h / (3.0 * h);
    let i_ref = 10f64.powf(DISPLAY_REF_DB / 10.0);
    let noise_amp = cfg.noise * (1.0 + 3.0 * degrade);
    let scale = (10.0 / cfg.dynamic_range_db) as f32;
    let mut pixels = vec![0f32; n * n];
    for (r, row) in pixels.chunks_exact_mut(n).enumerate() {
        let d = (r as f64 + 0.5) * pixel_h;
        let half = 0.5 * probe.width(d);
        let loss = probe.loss_db(d);
        let signal_gain = (10f64.powf(-(1.0 - cfg.tgc) * loss / 10.0) / i_ref) as f32;
        let noise_gain = (noise_amp * noise_amp * 10f64.powf(cfg.tgc * loss / 10.0) / i_ref) as f32;
        let fk = echo.map(|e| (f64::from(e.iz_top) * h - (probe.z - d)) / h);
        for (c, px) in row.iter_mut().enumerate() {
            let u = ((c as f64 + 0.5) / n as f64 - 0.5) * cfg.far_width;
            if u.abs() > half {
                continue;
            }
            let signal = match (echo, fk) {
                (Some(e), Some(fk)) => {
                    let fc = (probe.x + u) / h - f64::from(e.ix0);
                    (e.sample(fk - dk, fc) + e.sample(fk, fc) + e.sample(fk + dk, fc)) / 3.0
                }
                _ => 0.0,
            };
            let noise = -unit(mix32(key.wrapping_add(((r * n + c) as u32).wrapping_mul(0x9e37_79b9)))).ln();
            let total = signal * signal_gain + noise * noise_gain;
            *px = (1.0 + scale * total.max(1e-30).log10()).clamp(0.0, 1.0);
        }
    }
    pixels
}
