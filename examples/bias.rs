use nalgebra::{Vector2, Vector3};
use opencv::prelude::*;
use tendonscope::model::*;
use tendonscope::twin::*;
use tendonscope::vision::centreline::*;
use tendonscope::vision::Rig;
fn main() {
    let rig = Rig::load("calib/rig.yaml").unwrap();
    let robot = Robot::paper(4);
    let args: Vec<String> = std::env::args().collect();
    let az: f64 = args.get(1).map(|s| s.parse().unwrap()).unwrap_or(240.0);
    let flat = args.get(2).is_some();
    let look = Appearance {
        light_azimuth_deg: az,
        flat_shading: flat,
        noise_sigma: 0.0,
        ..Appearance::default()
    };
    for (th, ph) in [(0.0, 0.0), (30.0, 270.0), (50.0, 90.0), (50.0, 0.0)] {
        let q = Configuration::from_degrees(th, ph, 157.0);
        let r = StereoRenderer::new(&rig, &robot, &look).unwrap();
        let imgs = r.render(Some(&q), 0).unwrap();
        for side in 0..2 {
            let pose = rig.cam_from_base(side).unwrap();
            let cam = rig.camera(side);
            let data = imgs[side].data_bytes().unwrap();
            let g = GreyView {
                data,
                w: 640,
                h: 480,
                polarity: Polarity::Bright,
            };
            let a = cam
                .project(&pose.apply(&Vector3::new(0.0, 0.0, 4.0)))
                .unwrap();
            let b = cam
                .project(&pose.apply(&Vector3::new(0.0, 0.0, 6.0)))
                .unwrap();
            let c = trace(&g, a, (b - a).normalize(), 24.0, 3.0, 400).unwrap();
            // projected true centreline polyline
            let poly: Vec<Vector2<f64>> = (0..=400)
                .map(|i| {
                    cam.project(&pose.apply(&arc_point(&q, q.length_mm * i as f64 / 400.0)))
                        .unwrap()
                })
                .collect();
            let mut sd = vec![];
            for p in &c.points[..c.points.len().saturating_sub(5)] {
                let mut best = (f64::MAX, 0.0);
                for s in poly.windows(2) {
                    let d = s[1] - s[0];
                    let t = ((p - s[0]).dot(&d) / d.norm_squared()).clamp(0.0, 1.0);
                    let v = p - (s[0] + d * t);
                    if v.norm() < best.0 {
                        best = (v.norm(), (d.x * v.y - d.y * v.x).signum() * v.norm());
                    }
                }
                sd.push(best.1);
            }
            let mean = sd.iter().sum::<f64>() / sd.len() as f64;
            let tip_true = *poly.last().unwrap();
            let tip_err = c.tip.map(|t| (t - tip_true).norm());
            let w = c.widths_px.iter().sum::<f64>() / c.widths_px.len() as f64;
            println!("th {th} ph {ph} side {side}: signed centre offset mean {mean:+.3} px, width {w:.2}, tip {:?} err {:?}", c.tip.map(|t| (t.x as i32, t.y as i32)), tip_err);
        }
    }
}
