//! `chute-cg snapshot`: a picture of one frame drawn by chute itself, PNG or SVG: the side
//! view (x–y, seen from +z) above the top view (x–z, seen from +y, z growing downwards),
//! on one scale, so shapes are true. The projection of a spherocylinder on a plane is a
//! capsule (the projected core segment widened by the radius), so each rod is drawn
//! exactly as one, coloured by v_x (viridis, with a colour bar); base spheres are grey.
//! Nearer particles are drawn over farther ones, and a particle crossing a periodic seam
//! is drawn again on the other side.

use std::path::Path;

use chute_formats::{channels, ParticleFrame, RunHeader, TimeWindow, TrajectoryReader};
use glam::DVec3;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::accumulate::rod_axis;
use crate::error::CgError;
use crate::file_commit::{commit, discard, partial_path};
use crate::plot::PixelMap;
use chute_plot::tick_label;

/// What to draw.
#[derive(Debug, Clone, PartialEq)]
pub struct SnapshotOptions {
    /// The frame nearest this time; `None`: the last frame.
    pub time: Option<f64>,
    /// Width of the picture in pixels (the height follows from the box).
    pub width: u32,
    /// v_x at the two ends of the colour scale; `None`: the frame's smallest and largest.
    pub velocity_range: Option<(f64, f64)>,
}

impl Default for SnapshotOptions {
    fn default() -> Self {
        SnapshotOptions {
            time: None,
            width: 1000,
            velocity_range: None,
        }
    }
}

/// What a snapshot drew, with the pixel geometry of its panels.
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    /// Step of the frame drawn.
    pub step: u64,
    /// Time of the frame drawn.
    pub time: f64,
    /// Picture size in pixels (width, height).
    pub size: (u32, u32),
    /// Side view: chart x = x, chart y = y.
    pub side: PixelMap,
    /// Top view: chart x = x, chart y = −z (z grows downwards).
    pub top: PixelMap,
    /// v_x at the ends of the colour scale.
    pub velocity_range: (f64, f64),
}

/// Grey of the base spheres.
pub const BASE_GREY: RGBColor = RGBColor(150, 150, 150);
/// Width of the colour bar strip at the right, pixels.
const BAR_STRIP: u32 = 150;
/// Fixed parts of a panel (pixels): title strip, chart margin, axis label areas.
const TITLE: u32 = 34;
const MARGIN: u32 = 12;
const X_LABELS: u32 = 45;
const Y_LABELS: u32 = 70;
/// Tallest picture drawn, pixels (a bitmap of 20000 × 20000 is 1.2 GB).
const MAX_HEIGHT: u32 = 20_000;
/// Segments of each half circle of a capsule.
const ARC_SEGMENTS: usize = 16;

/// The colour of v_x on the scale `range` (clamped to its ends).
pub fn velocity_colour(v: f64, range: (f64, f64)) -> RGBColor {
    let (lo, hi) = range;
    let f = if hi > lo {
        ((v - lo) / (hi - lo)).clamp(0.0, 1.0)
    } else {
        0.5
    };
    ViridisRGB::get_color(f)
}

/// A particle as drawn: centre, unit axis, half core length, radius, fill colour.
struct Body {
    centre: DVec3,
    axis: DVec3,
    half_core: f64,
    radius: f64,
    colour: RGBColor,
}

/// The particles of a frame and the base, ready to project.
struct Scene {
    bodies: Vec<Body>,
    box_size: DVec3,
    periodic: [bool; 3],
    /// Side view height range.
    y_range: (f64, f64),
}

fn wrap(mut p: DVec3, box_size: DVec3, periodic: [bool; 3]) -> DVec3 {
    for a in 0..3 {
        if periodic[a] && box_size[a] > 0.0 {
            p[a] = p[a].rem_euclid(box_size[a]);
        }
    }
    p
}

fn scene(frame: &ParticleFrame, header: &RunHeader, range: (f64, f64)) -> Scene {
    let box_size = DVec3::from_array(header.box_size);
    let mut bodies = Vec::with_capacity(frame.positions.len() + header.base.radii.len());
    for (c, r) in header.base.centres.iter().zip(&header.base.radii) {
        bodies.push(Body {
            centre: wrap(
                DVec3::from_array(c.map(f64::from)),
                box_size,
                header.periodic,
            ),
            axis: DVec3::X,
            half_core: 0.0,
            radius: *r as f64,
            colour: BASE_GREY,
        });
    }
    for (i, &s) in header.particle_species.iter().enumerate() {
        let species = &header.species[s as usize];
        bodies.push(Body {
            centre: wrap(
                DVec3::from_array(frame.positions[i].map(f64::from)),
                box_size,
                header.periodic,
            ),
            axis: rod_axis(frame.orientations[i]),
            half_core: 0.5 * species.core_length,
            radius: species.radius,
            colour: velocity_colour(frame.velocities[i][0] as f64, range),
        });
    }
    let top = bodies
        .iter()
        .map(|b| b.centre.y + b.half_core * b.axis.y.abs() + b.radius)
        .fold(0.0, f64::max);
    let bottom = bodies
        .iter()
        .map(|b| b.centre.y - b.half_core * b.axis.y.abs() - b.radius)
        .fold(header.wall_y.unwrap_or(0.0), f64::min);
    // The box is open at the top; a particle thrown above it is left out of the picture
    // rather than stretching it.
    let top = top.min(header.box_size[1].max(bottom + 1e-9));
    let pad = 0.03 * (top - bottom).max(1e-9);
    Scene {
        bodies,
        box_size,
        periodic: header.periodic,
        y_range: (bottom - pad, top + pad),
    }
}

/// The outline of a capsule with core from `a` to `b` (chart coordinates) and radius `r`.
fn capsule(a: (f64, f64), b: (f64, f64), r: f64) -> Vec<(f64, f64)> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let phi = dy.atan2(dx);
    let mut points = Vec::with_capacity(2 * ARC_SEGMENTS + 2);
    for (end, start) in [
        (b, phi - 0.5 * std::f64::consts::PI),
        (a, phi + 0.5 * std::f64::consts::PI),
    ] {
        for k in 0..=ARC_SEGMENTS {
            let t = start + std::f64::consts::PI * k as f64 / ARC_SEGMENTS as f64;
            points.push((end.0 + r * t.cos(), end.1 + r * t.sin()));
        }
    }
    points
}

/// One of the two views: which world axes are the chart's x and y (the chart y is negated
/// for the top view, so z grows downwards) and which is the depth towards the viewer.
#[derive(Clone, Copy)]
struct View {
    horizontal: usize,
    vertical: usize,
    flip_vertical: bool,
    depth: usize,
}

const SIDE: View = View {
    horizontal: 0,
    vertical: 1,
    flip_vertical: false,
    depth: 2,
};
const TOP: View = View {
    horizontal: 0,
    vertical: 2,
    flip_vertical: true,
    depth: 1,
};

impl View {
    fn project(&self, p: DVec3) -> (f64, f64) {
        let v = p[self.vertical];
        (p[self.horizontal], if self.flip_vertical { -v } else { v })
    }

    /// Shifts by whole box lengths that bring the parts of a body beyond a periodic seam
    /// back into view (the body itself first).
    fn images(&self, body: &Body, scene: &Scene) -> Vec<DVec3> {
        let mut shifts = vec![DVec3::ZERO];
        for axis in [self.horizontal, self.vertical] {
            if !scene.periodic[axis] {
                continue;
            }
            let length = scene.box_size[axis];
            let reach = body.half_core * body.axis[axis].abs() + body.radius;
            let mut more = Vec::new();
            for s in &shifts {
                let mut unit = DVec3::ZERO;
                unit[axis] = length;
                if body.centre[axis] - reach < 0.0 {
                    more.push(*s + unit);
                }
                if body.centre[axis] + reach > length {
                    more.push(*s - unit);
                }
            }
            shifts.extend(more);
        }
        shifts
    }
}

fn draw_bodies<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    scene: &Scene,
    view: View,
    chart_range: ((f64, f64), (f64, f64)),
    title: &str,
    axis_names: (&str, &str),
) -> Result<PixelMap, String> {
    let (title_strip, chart_area) = area.split_vertically(TITLE);
    title_strip
        .draw_text(
            title,
            &("sans-serif", 20).into_font().color(&BLACK),
            (Y_LABELS as i32, 8),
        )
        .map_err(|e| e.to_string())?;
    let ((x0, x1), (y0, y1)) = chart_range;
    let mut chart = ChartBuilder::on(&chart_area)
        .margin(MARGIN)
        .x_label_area_size(X_LABELS)
        .y_label_area_size(Y_LABELS)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| e.to_string())?;
    let flip = view.flip_vertical;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(axis_names.0)
        .y_desc(axis_names.1)
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 17))
        .x_label_formatter(&|v| tick_label(*v))
        // The top view's chart y is −z. Tick values come with rounding (−1e-16 for 0).
        .y_label_formatter(&|v| {
            let v = if flip { -*v } else { *v };
            tick_label(if v.abs() < 1e-9 * (y1 - y0) { 0.0 } else { v })
        })
        .draw()
        .map_err(|e| e.to_string())?;
    let mut order: Vec<&Body> = scene.bodies.iter().collect();
    order.sort_by(|a, b| a.centre[view.depth].total_cmp(&b.centre[view.depth]));
    for body in order {
        for shift in view.images(body, scene) {
            let c = body.centre + shift;
            let a = view.project(c - body.half_core * body.axis);
            let b = view.project(c + body.half_core * body.axis);
            let outline = capsule(a, b, body.radius);
            let edge = body.colour.mix(1.0);
            let dark = RGBColor(
                (edge.0 as f64 * 0.55) as u8,
                (edge.1 as f64 * 0.55) as u8,
                (edge.2 as f64 * 0.55) as u8,
            );
            chart
                .draw_series(std::iter::once(Polygon::new(
                    outline.clone(),
                    body.colour.filled(),
                )))
                .map_err(|e| e.to_string())?;
            let mut closed = outline;
            closed.push(closed[0]);
            chart
                .draw_series(std::iter::once(PathElement::new(closed, dark)))
                .map_err(|e| e.to_string())?;
        }
    }
    let (px, py) = chart.plotting_area().get_pixel_range();
    Ok(PixelMap {
        x_pixels: (px.start, px.end),
        y_pixels: (py.start, py.end),
        x_range: (x0, x1),
        y_range: (y0, y1),
    })
}

fn draw_colour_bar<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    range: (f64, f64),
) -> Result<(), String> {
    let (lo, hi) = if range.1 > range.0 {
        range
    } else {
        (range.0 - 0.5, range.0 + 0.5)
    };
    let mut chart = ChartBuilder::on(area)
        .margin_top(TITLE + MARGIN)
        .margin_bottom(MARGIN + X_LABELS)
        .margin_left(10)
        .margin_right(10)
        .y_label_area_size(80)
        .build_cartesian_2d(0.0..1.0, lo..hi)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_desc("v_x [L T^-1]")
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 17))
        .y_label_formatter(&|v| tick_label(*v))
        .draw()
        .map_err(|e| e.to_string())?;
    let steps = 200;
    chart
        .draw_series((0..steps).map(|k| {
            let a = lo + (hi - lo) * k as f64 / steps as f64;
            let b = lo + (hi - lo) * (k + 1) as f64 / steps as f64;
            Rectangle::new(
                [(0.0, a), (1.0, b)],
                velocity_colour(0.5 * (a + b), (lo, hi)).filled(),
            )
        }))
        .map_err(|e| e.to_string())?;
    Ok(())
}

/// Pixel heights of the two panels for a picture `width` wide: one scale for both views.
fn panel_heights(width: u32, scene: &Scene) -> (u32, u32) {
    let plot_width = width
        .saturating_sub(BAR_STRIP + 2 * MARGIN + Y_LABELS)
        .max(50) as f64;
    let scale = plot_width / scene.box_size.x;
    let fixed = TITLE + 2 * MARGIN + X_LABELS;
    let side = (scale * (scene.y_range.1 - scene.y_range.0)).round() as u32;
    let top = (scale * scene.box_size.z).round() as u32;
    (fixed + side, fixed + top)
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    scene: &Scene,
    heights: (u32, u32),
    title: &str,
    range: (f64, f64),
) -> Result<(PixelMap, PixelMap), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let width = root.dim_in_pixel().0;
    let (views, bar) = root.split_horizontally(width - BAR_STRIP);
    let (side_area, top_area) = views.split_vertically(heights.0);
    let (lx, lz) = (scene.box_size.x, scene.box_size.z);
    let side = draw_bodies(
        &side_area,
        scene,
        SIDE,
        ((0.0, lx), scene.y_range),
        &format!("{title}: side view (x–y)"),
        ("x [L]", "y [L]"),
    )?;
    let top = draw_bodies(
        &top_area,
        scene,
        TOP,
        ((0.0, lx), (-lz, 0.0)),
        "top view (x–z, seen from above)",
        ("x [L]", "z [L]"),
    )?;
    draw_colour_bar(&bar, range)?;
    root.present().map_err(|e| e.to_string())?;
    Ok((side, top))
}

/// The frame nearest `time` (the last frame when `None`).
fn pick_frame(reader: &TrajectoryReader, time: Option<f64>) -> Result<ParticleFrame, CgError> {
    let source = reader.path().display().to_string();
    let info = reader
        .channels()
        .into_iter()
        .find(|c| c.topic == channels::PARTICLES && c.message_count > 0)
        .ok_or_else(|| CgError::input(&source, "the file has no particle frames"))?;
    let target = time.unwrap_or(info.last_time);
    if !target.is_finite() {
        return Err(CgError::parameter("--t", target, "must be a finite time"));
    }
    let h = reader.header();
    let spacing = (h.particle_interval as f64 * h.dt).max(0.0) * 1.001 + 1e-9;
    if target < info.first_time - spacing || target > info.last_time + spacing {
        return Err(CgError::parameter(
            "--t",
            target,
            format!(
                "no particle frame near it in {source}; its {} frames span t = {} .. {}",
                info.message_count, info.first_time, info.last_time
            ),
        ));
    }
    // The first window around the target that holds a frame holds the nearest one. It
    // starts one frame interval wide each side (frames every particle_interval steps) and
    // doubles, so only the frames near the target are decoded.
    let mut half_width = spacing;
    loop {
        let window = TimeWindow::new(target - half_width, target + half_width);
        let mut best: Option<ParticleFrame> = None;
        for frame in reader.particle_frames(window, 1)? {
            let frame = frame?;
            if best
                .as_ref()
                .is_none_or(|b| (frame.time - target).abs() < (b.time - target).abs())
            {
                best = Some(frame);
            }
        }
        if let Some(frame) = best {
            return Ok(frame);
        }
        half_width *= 2.0;
    }
}

/// Draws the frame of `path` chosen by `options` into `out` (`.png` or `.svg`).
pub fn snapshot(path: &Path, out: &Path, options: &SnapshotOptions) -> Result<Snapshot, CgError> {
    let kind = out.extension().and_then(|e| e.to_str()).unwrap_or("");
    if kind != "png" && kind != "svg" {
        return Err(CgError::parameter(
            "-o",
            out.display(),
            "the picture must end in .png or .svg",
        ));
    }
    if options.width < 400 || options.width > 20_000 {
        return Err(CgError::parameter(
            "--width",
            options.width,
            "must be 400 to 20000 pixels",
        ));
    }
    if let Some((lo, hi)) = options.velocity_range {
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(CgError::parameter(
                "--v-range",
                format!("{lo},{hi}"),
                "must be two finite numbers MIN,MAX with MIN < MAX",
            ));
        }
    }
    let reader = TrajectoryReader::open(path)?;
    let header = reader.header();
    crate::header::SceneInfo::from_header(header, &path.display().to_string())?;
    let frame = pick_frame(&reader, options.time)?;
    if frame.positions.len() != header.particle_species.len()
        || frame.orientations.len() != header.particle_species.len()
        || frame.velocities.len() != header.particle_species.len()
    {
        return Err(CgError::input(
            path.display().to_string(),
            format!(
                "particle frame at step {} does not hold the header's {} particles",
                frame.step,
                header.particle_species.len()
            ),
        ));
    }
    let range = options.velocity_range.unwrap_or_else(|| {
        frame
            .velocities
            .iter()
            .map(|v| v[0] as f64)
            .filter(|v| v.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(v), b.max(v))
            })
    });
    let range = if range.0.is_finite() {
        range
    } else {
        (0.0, 1.0)
    };
    let scene = scene(&frame, header, range);
    let heights = panel_heights(options.width, &scene);
    let size = (options.width, heights.0 + heights.1);
    if size.1 > MAX_HEIGHT {
        return Err(CgError::parameter(
            "--width",
            options.width,
            format!(
                "the box ({:?}) at this width makes a picture {} pixels tall (at most {MAX_HEIGHT}); give a smaller --width",
                header.box_size, size.1
            ),
        ));
    }
    let title = format!("t = {:.4}, step {}", frame.time, frame.step);
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| CgError::output(dir, e))?;
    }
    // Drawn under a partial name and renamed when complete: a half-drawn picture would
    // pass for a snapshot.
    let partial = partial_path(out);
    let drawn = if kind == "png" {
        draw(
            BitMapBackend::new(&partial, size).into_drawing_area(),
            &scene,
            heights,
            &title,
            range,
        )
    } else {
        draw(
            SVGBackend::new(&partial, size).into_drawing_area(),
            &scene,
            heights,
            &title,
            range,
        )
    };
    let (side, top) = drawn
        .and_then(|panels| {
            commit(&partial, out)
                .map(|()| panels)
                .map_err(|e| e.to_string())
        })
        .map_err(|e| {
            discard(&partial);
            CgError::output(out, e)
        })?;
    Ok(Snapshot {
        step: frame.step,
        time: frame.time,
        size,
        side,
        top,
        velocity_range: range,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn capsule_outline_reaches_radius_beyond_the_core_ends() {
        let outline = capsule((0.0, 0.0), (2.0, 0.0), 0.5);
        let x_max = outline.iter().map(|p| p.0).fold(f64::MIN, f64::max);
        let x_min = outline.iter().map(|p| p.0).fold(f64::MAX, f64::min);
        let y_max = outline.iter().map(|p| p.1).fold(f64::MIN, f64::max);
        assert!((x_max - 2.5).abs() < 1e-12 && (x_min + 0.5).abs() < 1e-12);
        assert!((y_max - 0.5).abs() < 1e-12);
    }

    #[test]
    fn colour_scale_runs_from_dark_to_light_and_clamps() {
        let range = (-1.0, 3.0);
        assert_eq!(velocity_colour(-5.0, range), velocity_colour(-1.0, range));
        assert_eq!(velocity_colour(3.0, range), ViridisRGB::get_color(1.0));
        assert_ne!(velocity_colour(1.0, range), velocity_colour(3.0, range));
    }
}
