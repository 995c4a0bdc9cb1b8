//! Ray–geometry intersections in the base frame: the catheter as a tube around a
//! finely sampled constant-curvature centreline, a flat end face, and the mount.

use crate::model::{arc_frame, Configuration};
use nalgebra::Vector3;

/// Centreline segments: chord sagitta at θ = 90° over 160 mm is 0.002 mm (< 0.01 px).
pub const TUBE_SEGMENTS: usize = 128;
/// Joint overlap along each chord, so the outer side of a bend has no wedge gaps.
const JOINT_OVERLAP_MM: f64 = 0.15;

#[derive(Debug, Clone, Copy)]
pub struct Ray {
    pub origin: Vector3<f64>,
    pub dir: Vector3<f64>,
}

/// What a ray hit first.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Surface {
    /// Tube body at arc length `s_mm`.
    Body {
        s_mm: f64,
    },
    EndFace,
    Mount,
    MountFace,
}

#[derive(Debug, Clone, Copy)]
pub struct Hit {
    pub depth: f64,
    pub normal: Vector3<f64>,
    pub surface: Surface,
    pub point: Vector3<f64>,
}

pub struct Tube {
    pub nodes: Vec<Vector3<f64>>,
    pub s_mm: Vec<f64>,
    pub radius_mm: f64,
    pub tip: Vector3<f64>,
    pub tip_tangent: Vector3<f64>,
    /// Where a cap begins (the bending section's end, on the axis), if there is one.
    pub cap_from: Option<Vector3<f64>>,
}

impl Tube {
    /// Whether a hit is on the cap (its side or its end face): past the plane across
    /// the axis where the bending section ends. (Not by arc length: the segments
    /// overlap at their joints, and there the arc length is clamped to the joint's.)
    pub fn on_cap(&self, hit: &Hit) -> bool {
        self.cap_from.is_some_and(|c| match hit.surface {
            Surface::Body { .. } => (hit.point - c).dot(&self.tip_tangent) > 0.0,
            Surface::EndFace => true,
            _ => false,
        })
    }
}

pub struct Mount {
    pub radius_mm: f64,
    pub height_mm: f64,
}

impl Tube {
    /// The bending section and, past its end, a rigid straight cap of `cap_mm` along
    /// the tip's tangent (arc lengths beyond `Lc` are the cap's).
    pub fn with_cap(q: &Configuration, radius_mm: f64, cap_mm: f64) -> Self {
        let mut s_mm: Vec<f64> = (0..=TUBE_SEGMENTS)
            .map(|i| q.length_mm * i as f64 / TUBE_SEGMENTS as f64)
            .collect();
        let mut nodes: Vec<Vector3<f64>> = s_mm.iter().map(|s| arc_frame(q, *s).point_mm).collect();
        let f = arc_frame(q, q.length_mm);
        let mut tip = f.point_mm;
        if cap_mm > 0.0 {
            tip = f.point_mm + f.tangent * cap_mm;
            nodes.push(tip);
            s_mm.push(q.length_mm + cap_mm);
        }
        Tube {
            nodes,
            s_mm,
            radius_mm,
            tip,
            tip_tangent: f.tangent,
            cap_from: (cap_mm > 0.0).then_some(f.point_mm),
        }
    }

    /// Segments of the centreline (the cap's included).
    pub fn segments(&self) -> usize {
        self.nodes.len() - 1
    }

    /// Front intersection with the cylinder around segment `j`, clipped to the segment
    /// (with a small joint overlap), to the base plane and to the end-face plane.
    fn hit_segment(&self, ray: &Ray, j: usize) -> Option<Hit> {
        let p = self.nodes[j];
        let seg = self.nodes[j + 1] - p;
        let len = seg.norm();
        let e = seg / len;
        let (lambda, h) = cylinder_front(ray, &p, &e, self.radius_mm)?;
        let mu = (h - p).dot(&e);
        let lo = if j == 0 { 0.0 } else { -JOINT_OVERLAP_MM };
        let hi = if j + 2 == self.nodes.len() {
            len + JOINT_OVERLAP_MM
        } else {
            len + JOINT_OVERLAP_MM
        };
        if mu < lo || mu > hi {
            return None;
        }
        if j + 2 == self.nodes.len() && (h - self.tip).dot(&self.tip_tangent) > 0.0 {
            return None;
        }
        if j == 0 && h.z < 0.0 {
            return None;
        }
        let axis = p + e * mu;
        Some(Hit {
            depth: lambda,
            normal: (h - axis) / self.radius_mm,
            surface: Surface::Body {
                s_mm: self.s_mm[j] + mu.clamp(0.0, len) / len * (self.s_mm[j + 1] - self.s_mm[j]),
            },
            point: h,
        })
    }

    /// Nearest hit among segments `lo..=hi` and the end face.
    pub fn hit(&self, ray: &Ray, lo: usize, hi: usize) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        let last = self.nodes.len() - 2;
        for j in lo..=hi.min(last) {
            if let Some(h) = self.hit_segment(ray, j) {
                if best.is_none_or(|b| h.depth < b.depth) {
                    best = Some(h);
                }
            }
        }
        if hi + 3 >= last {
            if let Some(h) = disk_front(ray, &self.tip, &self.tip_tangent, self.radius_mm) {
                if best.is_none_or(|b| h.0 < b.depth) {
                    best = Some(Hit {
                        depth: h.0,
                        normal: self.tip_tangent,
                        surface: Surface::EndFace,
                        point: h.1,
                    });
                }
            }
        }
        best
    }
}

impl Mount {
    /// The mount: a cylinder of `radius_mm` from the base plane up to −`height_mm`,
    /// with its lower face at z = 0 facing the tip.
    pub fn hit(&self, ray: &Ray) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        let axis = Vector3::new(0.0, 0.0, -1.0);
        if let Some((lambda, h)) = cylinder_front(ray, &Vector3::zeros(), &axis, self.radius_mm) {
            if h.z <= 0.0 && h.z >= -self.height_mm {
                best = Some(Hit {
                    depth: lambda,
                    normal: Vector3::new(h.x, h.y, 0.0) / self.radius_mm,
                    surface: Surface::Mount,
                    point: h,
                });
            }
        }
        if let Some((lambda, h)) = disk_front(ray, &Vector3::zeros(), &Vector3::z(), self.radius_mm)
        {
            if best.is_none_or(|b| lambda < b.depth) {
                best = Some(Hit {
                    depth: lambda,
                    normal: Vector3::z(),
                    surface: Surface::MountFace,
                    point: h,
                });
            }
        }
        best
    }
}

/// Front intersection of a ray with the infinite cylinder (point `p`, unit axis `e`).
fn cylinder_front(
    ray: &Ray,
    p: &Vector3<f64>,
    e: &Vector3<f64>,
    r: f64,
) -> Option<(f64, Vector3<f64>)> {
    let w0 = ray.origin - p;
    let dp = ray.dir - e * ray.dir.dot(e);
    let wp = w0 - e * w0.dot(e);
    let a = dp.norm_squared();
    if a < 1e-14 {
        return None;
    }
    let b = 2.0 * wp.dot(&dp);
    let c = wp.norm_squared() - r * r;
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return None;
    }
    let lambda = (-b - disc.sqrt()) / (2.0 * a);
    if lambda <= 0.0 {
        return None;
    }
    Some((lambda, ray.origin + ray.dir * lambda))
}

/// Intersection with a disk seen from its front (the side its normal points to).
fn disk_front(
    ray: &Ray,
    centre: &Vector3<f64>,
    normal: &Vector3<f64>,
    r: f64,
) -> Option<(f64, Vector3<f64>)> {
    let dn = ray.dir.dot(normal);
    if dn >= -1e-9 {
        return None;
    }
    let lambda = (centre - ray.origin).dot(normal) / dn;
    if lambda <= 0.0 {
        return None;
    }
    let h = ray.origin + ray.dir * lambda;
    if (h - centre).norm() <= r {
        Some((lambda, h))
    } else {
        None
    }
}
