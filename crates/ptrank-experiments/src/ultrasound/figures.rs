//! The ultrasound study's figures: agreement bars (Fig. 10), final images (Fig. 11), reward
//! traces and visited poses (Fig. 12) and the BO reward map (Fig. 13).

use std::path::Path;

use anyhow::{Result, anyhow};
use plotters::prelude::*;

use crate::plot::write_png;

/// A frame's pixels and its caption.
pub type Captioned = (Vec<f32>, String);
/// A row of captioned frames under a name.
pub type ImageRow = (String, Vec<Captioned>);
/// A visited pose and the reward seen there.
pub type Visit = ([f64; 3], f64);
/// A panel of visits under a name.
pub type PosePanel = (String, Vec<Visit>);

fn err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("drawing failed: {e}")
}

/// Kendall τ and Spearman ρ per method, as grouped bars.
pub fn agreement_bars(path: &Path, rows: &[(String, f64, f64)]) -> Result<()> {
    write_png(path, |file| {
        let root = BitMapBackend::new(file, (960, 480)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let n = rows.len().max(1);
        let mut chart = ChartBuilder::on(&root)
            .caption("Agreement with the rating model (held-out demonstrations)", ("sans-serif", 20))
            .margin(14)
            .x_label_area_size(20)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..n as f64, -1.0..1.0)
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .y_desc("Kendall τ-b (blue), Spearman ρ (orange)")
            .draw()
            .map_err(err)?;
        // One name under each pair of bars (plotters would pick its own, sparser, tick positions).
        chart
            .draw_series(
                rows.iter()
                    .enumerate()
                    .map(|(i, r)| Text::new(r.0.clone(), (i as f64 + 0.1, -0.93), ("sans-serif", 13).into_font())),
            )
            .map_err(err)?;
        for (i, (_, tau, rho)) in rows.iter().enumerate() {
            let x = i as f64;
            chart
                .draw_series([
                    Rectangle::new([(x + 0.15, 0.0), (x + 0.48, *tau)], RGBColor(31, 119, 180).filled()),
                    Rectangle::new([(x + 0.52, 0.0), (x + 0.85, *rho)], RGBColor(255, 127, 14).filled()),
                ])
                .map_err(err)?;
        }
        root.present().map_err(err)?;
        Ok(())
    })
}

/// Gray frames in a grid, one row per method, each captioned.
pub fn image_grid(path: &Path, side: usize, rows: &[ImageRow]) -> Result<()> {
    let cols = rows.iter().map(|r| r.1.len()).max().unwrap_or(1).max(1);
    let (cell, label_w, cap_h) = (side as i32 + 6, 150, 16);
    let w = (label_w + cols as i32 * cell) as u32;
    let h = (rows.len().max(1) as i32 * (cell + cap_h)) as u32;
    write_png(path, |file| {
        let root = BitMapBackend::new(file, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        for (r, (name, images)) in rows.iter().enumerate() {
            let y0 = r as i32 * (cell + cap_h);
            root.draw(&Text::new(name.clone(), (4, y0 + cell / 2), ("sans-serif", 14))).map_err(err)?;
            for (c, (pixels, caption)) in images.iter().enumerate() {
                let x0 = label_w + c as i32 * cell;
                for (i, v) in pixels.iter().enumerate() {
                    let g = (v.clamp(0.0, 1.0) * 255.0) as u8;
                    let (px, py) = ((i % side) as i32, (i / side) as i32);
                    root.draw_pixel((x0 + px, y0 + py), &RGBColor(g, g, g)).map_err(err)?;
                }
                root.draw(&Text::new(caption.clone(), (x0, y0 + side as i32 + 2), ("sans-serif", 12))).map_err(err)?;
            }
        }
        root.present().map_err(err)?;
        Ok(())
    })
}

/// Visited poses (x, y in mm) coloured by reward, one panel per method.
pub fn pose_scatter(path: &Path, panels: &[PosePanel]) -> Result<()> {
    write_png(path, |file| {
        let root = BitMapBackend::new(file, (480 * panels.len().max(1) as u32, 480)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let areas = root.split_evenly((1, panels.len().max(1)));
        for ((name, pts), area) in panels.iter().zip(areas) {
            let (x0, x1, y0, y1) = pts.iter().fold((f64::MAX, f64::MIN, f64::MAX, f64::MIN), |a, (p, _)| {
                (a.0.min(p[0] * 1e3), a.1.max(p[0] * 1e3), a.2.min(p[1] * 1e3), a.3.max(p[1] * 1e3))
            });
            if !(x0 < x1 && y0 < y1) {
                continue;
            }
            let (r0, r1) = pts.iter().fold((f64::MAX, f64::MIN), |a, (_, r)| (a.0.min(*r), a.1.max(*r)));
            let span = if r1 > r0 { r1 - r0 } else { 1.0 };
            let mut chart = ChartBuilder::on(&area)
                .caption(format!("{name}: visited poses by reward"), ("sans-serif", 16))
                .margin(10)
                .x_label_area_size(30)
                .y_label_area_size(40)
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(err)?;
            chart.configure_mesh().x_desc("x (mm)").y_desc("y (mm)").draw().map_err(err)?;
            chart
                .draw_series(pts.iter().map(|(p, r)| {
                    let c = ViridisRGB::get_color((r - r0) / span);
                    Circle::new((p[0] * 1e3, p[1] * 1e3), 3, c.filled())
                }))
                .map_err(err)?;
        }
        root.present().map_err(err)?;
        Ok(())
    })
}

/// A reward map over an x–y slice (mm), as a heat map.
pub fn reward_map(path: &Path, title: &str, xs: &[f64], ys: &[f64], values: &[f64]) -> Result<()> {
    write_png(path, |file| {
        let root = BitMapBackend::new(file, (560, 500)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let (v0, v1) = values.iter().fold((f64::MAX, f64::MIN), |a, v| (a.0.min(*v), a.1.max(*v)));
        let span = if v1 > v0 { v1 - v0 } else { 1.0 };
        let (dx, dy) = (xs.get(1).map_or(1.0, |x| x - xs[0]), ys.get(1).map_or(1.0, |y| y - ys[0]));
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(40)
            .build_cartesian_2d(xs[0] * 1e3..(xs[xs.len() - 1] + dx) * 1e3, ys[0] * 1e3..(ys[ys.len() - 1] + dy) * 1e3)
            .map_err(err)?;
        chart.configure_mesh().x_desc("x (mm)").y_desc("y (mm)").draw().map_err(err)?;
        chart
            .draw_series(xs.iter().enumerate().flat_map(|(i, x)| {
                ys.iter().enumerate().map(move |(j, y)| {
                    let c = ViridisRGB::get_color((values[i * ys.len() + j] - v0) / span);
                    Rectangle::new([(x * 1e3, y * 1e3), ((x + dx) * 1e3, (y + dy) * 1e3)], c.filled())
                })
            }))
            .map_err(err)?;
        root.present().map_err(err)?;
        Ok(())
    })
}
