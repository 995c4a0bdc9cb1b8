//! Ray-cast rendering of one stereo pair: background, mount, tube, end face; then
//! optical blur and sensor noise. Edges are anti-aliased by adaptive supersampling.

use super::appearance::{Appearance, Background, ColourScene};
use super::raytrace::{Hit, Mount, Ray, Surface, Tube};
use crate::model::{Configuration, Robot};
use crate::vision::rig::{Pose, PoseExt, Rig, View as Cam};
use crate::vision::Camera;
use nalgebra::{Matrix3, Vector2, Vector3};
use opencv::core::{Mat, Point, Scalar, Size, BORDER_REPLICATE, CV_32F, CV_8U};
use opencv::imgproc;
use opencv::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Sub-samples per axis in edge pixels: coverage in steps of 1/36.
const SUPERSAMPLE: usize = 6;
/// Mount radius relative to the catheter's, and its height above the base.
const MOUNT_RADIUS_FACTOR: f64 = 1.8;
const MOUNT_HEIGHT_MM: f64 = 120.0;

#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error("rig: {0}")]
    Rig(String),
    #[error("OpenCV: {0}")]
    Cv(#[from] opencv::Error),
    #[error("invalid configuration: {0}")]
    Config(String),
}

/// Undistorted normalised coordinates of every pixel centre, on a grid with one
/// pixel of margin so that sub-pixel rays interpolate inside it.
struct RayMap {
    w: usize,
    h: usize,
    xy: Vec<Vector2<f64>>,
}

impl RayMap {
    fn new(cam: &Camera, w: usize, h: usize) -> Self {
        let mut xy = Vec::with_capacity((w + 3) * (h + 3));
        for v in -1..=(h as i64 + 1) {
            for u in -1..=(w as i64 + 1) {
                xy.push(cam.undistort(Vector2::new(u as f64, v as f64)));
            }
        }
        RayMap { w, h, xy }
    }
    /// Bilinear interpolation; the map is smooth, so the error is far below 1e-6 px.
    fn at(&self, u: f64, v: f64) -> Vector2<f64> {
        let gw = self.w + 3;
        let fu = (u + 1.0).clamp(0.0, (self.w + 1) as f64 - 1e-9);
        let fv = (v + 1.0).clamp(0.0, (self.h + 1) as f64 - 1e-9);
        let (iu, iv) = (fu.floor() as usize, fv.floor() as usize);
        let (a, b) = (fu - iu as f64, fv - iv as f64);
        let i = iv * gw + iu;
        self.xy[i] * ((1.0 - a) * (1.0 - b))
            + self.xy[i + 1] * (a * (1.0 - b))
            + self.xy[i + gw] * ((1.0 - a) * b)
            + self.xy[i + gw + 1] * (a * b)
    }
}

struct View {
    camera: Camera,
    cam_from_base: Pose,
    base_from_cam_r: Matrix3<f64>,
    origin_base: Vector3<f64>,
    rays: RayMap,
    background: Vec<f32>,
}

/// A renderer bound to one rig, robot and look; backgrounds and ray maps are made once.
pub struct StereoRenderer {
    rig: Rig,
    robot: Robot,
    look: Appearance,
    views: [View; 2],
    mount: Mount,
    light: Vector3<f64>,
    texture_phase: [f64; 3],
}

impl StereoRenderer {
    pub fn new(rig: &Rig, robot: &Robot, look: &Appearance) -> Result<Self, RenderError> {
        let (w, h) = (rig.image_width as usize, rig.image_height as usize);
        let mut rng = ChaCha8Rng::seed_from_u64(look.seed);
        let mk = |cam: Cam, rng: &mut ChaCha8Rng| -> Result<View, RenderError> {
            let pose = rig.cam_from_base(cam).map_err(RenderError::Rig)?;
            let inv = pose.inverse();
            Ok(View {
                camera: rig.camera(cam).clone(),
                cam_from_base: pose,
                base_from_cam_r: *inv.rotation.matrix(),
                origin_base: inv.translation.vector,
                rays: RayMap::new(rig.camera(cam), w, h),
                background: make_background(w, h, look, rng)?,
            })
        };
        let views = [mk(Cam::Left, &mut rng)?, mk(Cam::Right, &mut rng)?];
        let (az, el) = (
            look.light_azimuth_deg.to_radians(),
            look.light_elevation_deg.to_radians(),
        );
        let light = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), -el.sin()).normalize();
        let texture_phase = [
            rng.gen_range(0.0..6.3),
            rng.gen_range(0.0..6.3),
            rng.gen_range(0.0..6.3),
        ];
        Ok(StereoRenderer {
            rig: rig.clone(),
            robot: robot.clone(),
            look: look.clone(),
            views,
            mount: Mount {
                radius_mm: robot.outer_radius_mm * MOUNT_RADIUS_FACTOR,
                height_mm: MOUNT_HEIGHT_MM,
            },
            light,
            texture_phase,
        })
    }

    pub fn rig(&self) -> &Rig {
        &self.rig
    }

    /// Renders both views of configuration `q` (`None`: no catheter); `frame` seeds
    /// the sensor noise so that every frame has its own.
    pub fn render(&self, q: Option<&Configuration>, frame: u64) -> Result<[Mat; 2], RenderError> {
        if let Some(q) = q {
            if !(q.theta_rad >= 0.0
                && q.length_mm > 0.0
                && q.theta_rad.is_finite()
                && q.phi_rad.is_finite())
            {
                return Err(RenderError::Config(format!("{q:?}")));
            }
        }
        let tube = q
            .filter(|_| self.look.catheter)
            .map(|q| Tube::with_cap(q, self.robot.outer_radius_mm, self.look.cap_length_mm));
        let a = self.render_view(0, tube.as_ref(), frame)?;
        let b = self.render_view(1, tube.as_ref(), frame)?;
        Ok([a, b])
    }

    fn shade(&self, hit: &Hit, view_dir: &Vector3<f64>, on_cap: bool) -> f64 {
        let look = &self.look;
        let cat = look.catheter_level;
        let mount = look.mount_level.unwrap_or(0.5 * cat);
        let (albedo, shininess, spec_gain) = match hit.surface {
            _ if on_cap => (look.cap_level.unwrap_or(cat), 25.0, 0.2),
            Surface::Body { s_mm } => {
                let p = self.texture_phase;
                let tex = if look.flat_shading {
                    1.0
                } else {
                    1.0 + 0.05 * (std::f64::consts::TAU * s_mm / 23.0 + p[0]).sin()
                        + 0.025 * (std::f64::consts::TAU * s_mm / 6.1 + p[1]).sin()
                };
                (cat * tex, 25.0, 0.25)
            }
            Surface::EndFace => (cat * 0.93, 25.0, 0.2),
            Surface::Mount | Surface::MountFace => {
                // Machined metal: darker, with grooves every 6 mm.
                let groove = if look.flat_shading {
                    1.0
                } else if (hit.point.z.abs() % 6.0) < 1.0 {
                    0.6
                } else {
                    1.0
                };
                (mount * groove, 60.0, 0.6)
            }
        };
        let value = if look.flat_shading {
            albedo
        } else {
            let n = hit.normal;
            let diffuse = n.dot(&self.light).max(0.0);
            let half = (self.light - view_dir).normalize();
            let spec = n.dot(&half).max(0.0).powf(shininess) * spec_gain * 255.0;
            albedo * (0.45 + 0.55 * diffuse) + spec
        };
        look.background_level + look.contrast * (value - look.background_level)
    }

    fn sample(
        &self,
        view: &View,
        tube: Option<&Tube>,
        range: Option<(usize, usize)>,
        u: f64,
        v: f64,
    ) -> Option<(f64, u8)> {
        let n = view.rays.at(u, v);
        let dir = (view.base_from_cam_r * Vector3::new(n.x, n.y, 1.0)).normalize();
        let ray = Ray {
            origin: view.origin_base,
            dir,
        };
        let mut best = self.mount.hit(&ray);
        if let (Some(t), Some((lo, hi))) = (tube, range) {
            if let Some(h) = t.hit(&ray, lo.saturating_sub(1), hi + 1) {
                if best.is_none_or(|b| h.depth < b.depth) {
                    best = Some(h);
                }
            }
        }
        best.map(|h| {
            let kind = match h.surface {
                Surface::Body { .. } | Surface::EndFace => 1,
                _ => 2,
            };
            let on_cap = tube.is_some_and(|t| t.on_cap(&h));
            (self.shade(&h, &dir, on_cap), kind)
        })
    }

    /// The pixel box (x0, y0, x1, y1, inclusive, 3 px of margin) of the mount's
    /// projection, if it has one.
    fn mount_box_px(
        &self,
        project: &dyn Fn(&Vector3<f64>) -> Option<(Vector2<f64>, f64)>,
        w: usize,
        h: usize,
    ) -> Option<PixelBox> {
        let mut mount_box = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for k in 0..24 {
            let a = k as f64 / 24.0 * std::f64::consts::TAU;
            for z in [0.0, -self.mount.height_mm] {
                let p = Vector3::new(
                    a.cos() * self.mount.radius_mm,
                    a.sin() * self.mount.radius_mm,
                    z,
                );
                if let Some((px, _)) = project(&p) {
                    mount_box = (
                        mount_box.0.min(px.x),
                        mount_box.1.min(px.y),
                        mount_box.2.max(px.x),
                        mount_box.3.max(px.y),
                    );
                }
            }
        }
        if mount_box.0 >= mount_box.2 {
            return None;
        }
        let (ax, ay) = (
            (mount_box.0 - 3.0).floor().max(0.0) as usize,
            (mount_box.1 - 3.0).floor().max(0.0) as usize,
        );
        let bx = ((mount_box.2 + 3.0).ceil().min(w as f64 - 1.0)).max(0.0) as usize;
        let by = ((mount_box.3 + 3.0).ceil().min(h as f64 - 1.0)).max(0.0) as usize;
        Some(PixelBox {
            x0: ax,
            y0: ay,
            x1: bx,
            y1: by,
        })
    }

    fn render_view(
        &self,
        side: usize,
        tube: Option<&Tube>,
        frame: u64,
    ) -> Result<Mat, RenderError> {
        let view = &self.views[side];
        let (w, h) = (
            self.rig.image_width as usize,
            self.rig.image_height as usize,
        );
        let mut img = view.background.clone();
        // Candidate segments per pixel from the projected segment boxes.
        let mut lo = vec![u16::MAX; w * h];
        let mut hi = vec![0u16; w * h];
        let mut roi = PixelBox {
            x0: w,
            y0: h,
            x1: 0,
            y1: 0,
        };
        let mut mark =
            |x0: f64, y0: f64, x1: f64, y1: f64, j: usize, lo: &mut [u16], hi: &mut [u16]| {
                let (ax, ay) = (
                    (x0.floor().max(0.0)) as usize,
                    (y0.floor().max(0.0)) as usize,
                );
                let (bx, by) = (
                    (x1.ceil().min(w as f64 - 1.0)) as isize,
                    (y1.ceil().min(h as f64 - 1.0)) as isize,
                );
                if bx < ax as isize || by < ay as isize {
                    return;
                }
                let (bx, by) = (bx as usize, by as usize);
                roi = roi.union(ax, ay, bx, by);
                for y in ay..=by {
                    for x in ax..=bx {
                        let i = y * w + x;
                        lo[i] = lo[i].min(j as u16);
                        hi[i] = hi[i].max(j as u16);
                    }
                }
            };
        let project = |p: &Vector3<f64>| -> Option<(Vector2<f64>, f64)> {
            let pc = view.cam_from_base.apply(p);
            view.camera.project(&pc).map(|px| (px, pc.z))
        };
        if let Some(t) = tube {
            for j in 0..t.segments() {
                let (Some((a, za)), Some((b, zb))) =
                    (project(&t.nodes[j]), project(&t.nodes[j + 1]))
                else {
                    continue;
                };
                let r_px = t.radius_mm * view.camera.fx() / za.min(zb) * 1.3 + 3.0;
                mark(
                    a.x.min(b.x) - r_px,
                    a.y.min(b.y) - r_px,
                    a.x.max(b.x) + r_px,
                    a.y.max(b.y) + r_px,
                    j,
                    &mut lo,
                    &mut hi,
                );
            }
        }
        // The mount's box (its segment index is irrelevant: u16::MAX marks "no tube").
        if let Some(b) = self.mount_box_px(&project, w, h) {
            roi = roi.union(b.x0, b.y0, b.x1, b.y1);
        }
        if roi.x0 <= roi.x1 && roi.y0 <= roi.y1 {
            let range_at = |u: f64, v: f64| {
                let (x, y) = (
                    u.round().clamp(0.0, w as f64 - 1.0) as usize,
                    v.round().clamp(0.0, h as f64 - 1.0) as usize,
                );
                let i = y * w + x;
                (lo[i] != u16::MAX).then(|| (lo[i] as usize, hi[i] as usize))
            };
            let sample = |u: f64, v: f64| self.sample(view, tube, range_at(u, v), u, v);
            adaptive_raster(roi, w, &mut img, &view.background, &sample);
        }
        finish_image(
            img,
            w,
            h,
            &self.look,
            noise_seed(self.look.seed, frame, side),
        )
    }
}

fn noise_seed(seed: u64, frame: u64, side: usize) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ frame.wrapping_mul(0xBF58_476D_1CE4_E5B9)
        ^ (side as u64 + 1).wrapping_mul(0x94D0_49BB_1331_11EB)
}

/// Blur, noise, brightness and 8-bit quantisation of a float image.
pub(crate) fn finish_image(
    mut img: Vec<f32>,
    w: usize,
    h: usize,
    look: &Appearance,
    seed: u64,
) -> Result<Mat, RenderError> {
    if look.blur_sigma_px > 0.0 {
        let src = Mat::new_rows_cols_with_data(h as i32, w as i32, &img)?.try_clone()?;
        let mut dst = Mat::default();
        imgproc::gaussian_blur(
            &src,
            &mut dst,
            Size::new(0, 0),
            look.blur_sigma_px,
            look.blur_sigma_px,
            BORDER_REPLICATE,
        )?;
        img.copy_from_slice(dst.data_typed::<f32>()?);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, look.noise_sigma.max(0.0))
        .map_err(|e| RenderError::Config(e.to_string()))?;
    let bytes: Vec<u8> = img
        .iter()
        .map(|v| {
            let n = if look.noise_sigma > 0.0 {
                noise.sample(&mut rng)
            } else {
                0.0
            };
            (*v as f64 * look.brightness + n).round().clamp(0.0, 255.0) as u8
        })
        .collect();
    let m = Mat::new_rows_cols_with_data(h as i32, w as i32, &bytes)?.try_clone()?;
    debug_assert_eq!(m.typ(), CV_8U);
    Ok(m)
}

fn make_background(
    w: usize,
    h: usize,
    look: &Appearance,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<f32>, RenderError> {
    let level = look.background_level;
    let mut out = vec![level as f32; w * h];
    if look.background == Background::Plain {
        return Ok(out);
    }
    let ang: f64 = rng.gen_range(0.0..std::f64::consts::TAU);
    let amp: f64 = rng.gen_range(18.0..32.0);
    let (ca, sa) = ang.sin_cos();
    let diag = ((w * w + h * h) as f64).sqrt();
    let waves: Vec<(f64, f64, f64, f64)> = (0..3)
        .map(|_| {
            (
                rng.gen_range(0.004..0.02),
                rng.gen_range(0.0..6.3),
                rng.gen_range(0.0..6.3),
                rng.gen_range(2.0..6.0),
            )
        })
        .collect();
    for y in 0..h {
        for x in 0..w {
            let (xf, yf) = (x as f64 - w as f64 / 2.0, y as f64 - h as f64 / 2.0);
            let mut v = level + amp * (xf * ca + yf * sa) / (diag / 2.0);
            if look.background == Background::Cluttered {
                for (f, a, p, g) in &waves {
                    v += g * (f * (xf * a.cos() + yf * a.sin()) + p).sin();
                }
            }
            out[y * w + x] = v as f32;
        }
    }
    if look.background == Background::Cluttered {
        draw_clutter(&mut out, w, h, level, rng)?;
    }
    Ok(out)
}

/// Clutter drawn on a float layer: blobs, bars and lines of varied grey, then
/// softened as an out-of-focus background would be.
fn draw_clutter(
    out: &mut [f32],
    w: usize,
    h: usize,
    level: f64,
    rng: &mut ChaCha8Rng,
) -> Result<(), RenderError> {
    let mut layer = Mat::new_rows_cols_with_data(h as i32, w as i32, &*out)?.try_clone()?;
    let shapes = rng.gen_range(8..14);
    for _ in 0..shapes {
        let g = level + rng.gen_range(-45.0..85.0);
        let c = Scalar::all(g);
        let centre = Point::new(rng.gen_range(0..w as i32), rng.gen_range(0..h as i32));
        match rng.gen_range(0..3) {
            0 => {
                let axes = Size::new(rng.gen_range(8..60), rng.gen_range(8..60));
                imgproc::ellipse(
                    &mut layer,
                    centre,
                    axes,
                    rng.gen_range(0.0..180.0),
                    0.0,
                    360.0,
                    c,
                    -1,
                    imgproc::LINE_8,
                    0,
                )?;
            }
            1 => {
                let end = Point::new(
                    centre.x + rng.gen_range(-200..200),
                    centre.y + rng.gen_range(-200..200),
                );
                imgproc::line(
                    &mut layer,
                    centre,
                    end,
                    c,
                    rng.gen_range(6..20),
                    imgproc::LINE_8,
                    0,
                )?;
            }
            _ => {
                let end = Point::new(
                    centre.x + rng.gen_range(-300..300),
                    centre.y + rng.gen_range(-300..300),
                );
                imgproc::line(
                    &mut layer,
                    centre,
                    end,
                    c,
                    rng.gen_range(1..3),
                    imgproc::LINE_8,
                    0,
                )?;
            }
        }
    }
    let mut soft = Mat::default();
    imgproc::gaussian_blur(
        &layer,
        &mut soft,
        Size::new(0, 0),
        1.8,
        1.8,
        BORDER_REPLICATE,
    )?;
    debug_assert_eq!(soft.typ(), CV_32F);
    out.copy_from_slice(soft.data_typed::<f32>()?);
    Ok(())
}

/// A box of pixels, corners inclusive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct PixelBox {
    pub x0: usize,
    pub y0: usize,
    pub x1: usize,
    pub y1: usize,
}

impl PixelBox {
    /// The smallest box holding this one and (ax, ay)–(bx, by).
    fn union(self, ax: usize, ay: usize, bx: usize, by: usize) -> PixelBox {
        PixelBox {
            x0: self.x0.min(ax),
            y0: self.y0.min(ay),
            x1: self.x1.max(bx),
            y1: self.y1.max(by),
        }
    }
}

/// Fills `img` inside `roi` from `sample(u, v)` →
/// (grey, kind): a pixel whose centre and four corners see the same kind takes the
/// centre value; any other is supersampled, so edges get their exact coverage.
pub(crate) fn adaptive_raster(
    roi: PixelBox,
    w: usize,
    img: &mut [f32],
    background: &[f32],
    sample: &dyn Fn(f64, f64) -> Option<(f64, u8)>,
) {
    let PixelBox { x0, y0, x1, y1 } = roi;
    let cw = x1 - x0 + 2;
    let mut corner = vec![0u8; cw * (y1 - y0 + 2)];
    for cy in 0..(y1 - y0 + 2) {
        for cx in 0..cw {
            let (u, v) = ((x0 + cx) as f64 - 0.5, (y0 + cy) as f64 - 0.5);
            corner[cy * cw + cx] = sample(u, v).map_or(0, |s| s.1);
        }
    }
    let inv = 1.0 / (SUPERSAMPLE * SUPERSAMPLE) as f64;
    for y in y0..=y1 {
        for x in x0..=x1 {
            let c = sample(x as f64, y as f64);
            let kind = c.map_or(0, |s| s.1);
            let (cx, cy) = (x - x0, y - y0);
            let same = [
                corner[cy * cw + cx],
                corner[cy * cw + cx + 1],
                corner[(cy + 1) * cw + cx],
                corner[(cy + 1) * cw + cx + 1],
            ]
            .iter()
            .all(|k| *k == kind);
            let i = y * w + x;
            let bg = background[i] as f64;
            img[i] = if same {
                c.map_or(bg, |s| s.0) as f32
            } else {
                let mut acc = 0.0;
                for sy in 0..SUPERSAMPLE {
                    for sx in 0..SUPERSAMPLE {
                        let u = x as f64 - 0.5 + (sx as f64 + 0.5) / SUPERSAMPLE as f64;
                        let v = y as f64 - 0.5 + (sy as f64 + 0.5) / SUPERSAMPLE as f64;
                        acc += sample(u, v).map_or(bg, |s| s.0);
                    }
                }
                (acc * inv) as f32
            };
        }
    }
}

/// One stereo pair of `q` for a rig, robot and look (convenience for tests).
pub fn render_pair(
    rig: &Rig,
    robot: &Robot,
    look: &Appearance,
    q: Option<&Configuration>,
) -> Result<[Mat; 2], RenderError> {
    StereoRenderer::new(rig, robot, look)?.render(q, 0)
}

/// Anything that renders a stereo pair of a configuration (or of the empty scene).
pub trait PairRenderer: Sync {
    fn render(&self, q: Option<&Configuration>, frame: u64) -> Result<[Mat; 2], RenderError>;
    /// The rig it renders through.
    fn rig(&self) -> &Rig;
}

impl PairRenderer for StereoRenderer {
    fn render(&self, q: Option<&Configuration>, frame: u64) -> Result<[Mat; 2], RenderError> {
        StereoRenderer::render(self, q, frame)
    }
    fn rig(&self) -> &Rig {
        StereoRenderer::rig(self)
    }
}

/// A colour scene: one grey renderer per channel (R, G, B), merged into BGR images.
pub struct ColourRenderer {
    channels: [StereoRenderer; 3],
}

impl ColourRenderer {
    pub fn new(
        rig: &Rig,
        robot: &Robot,
        look: &Appearance,
        scene: &ColourScene,
    ) -> Result<Self, RenderError> {
        Ok(ColourRenderer {
            channels: [
                StereoRenderer::new(rig, robot, &scene.channel(look, 0))?,
                StereoRenderer::new(rig, robot, &scene.channel(look, 1))?,
                StereoRenderer::new(rig, robot, &scene.channel(look, 2))?,
            ],
        })
    }
}

impl PairRenderer for ColourRenderer {
    fn render(&self, q: Option<&Configuration>, frame: u64) -> Result<[Mat; 2], RenderError> {
        let [r, g, b] = [0, 1, 2].map(|k| self.channels[k].render(q, frame));
        let (r, g, b) = (r?, g?, b?);
        let merge = |side: usize| -> Result<Mat, RenderError> {
            let mut v = opencv::core::Vector::<Mat>::new();
            // OpenCV's channel order is B, G, R.
            v.push(b[side].clone());
            v.push(g[side].clone());
            v.push(r[side].clone());
            let mut out = Mat::default();
            opencv::core::merge(&v, &mut out)?;
            Ok(out)
        };
        Ok([merge(0)?, merge(1)?])
    }
    fn rig(&self) -> &Rig {
        self.channels[0].rig()
    }
}
