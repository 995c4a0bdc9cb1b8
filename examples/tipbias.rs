use nalgebra::Vector3;
use opencv::prelude::*;
use tendonscope::model::*;
use tendonscope::twin::*;
use tendonscope::vision::centreline::*;
use tendonscope::vision::Rig;
fn main() {
    let rig = Rig::load("calib/rig.yaml").unwrap();
    let robot = Robot::paper(4);
    let flat = std::env::args().nth(1).is_some();
    let look = Appearance {
        noise_sigma: 0.0,
        flat_shading: flat,
        ..Appearance::default()
    };
    let rnd = StereoRenderer::new(&rig, &robot, &look).unwrap();
    for (th, ph) in [
        (0.0, 0.0),
        (45.0, 90.0),
        (45.0, 100.0),
        (80.0, 230.0),
        (70.0, 250.0),
        (50.0, 0.0),
        (30.0, 270.0),
    ] {
        let q = Configuration::from_degrees(th, ph, 155.0);
        let imgs = rnd.render(Some(&q), 0).unwrap();
        let tipf = arc_frame(&q, q.length_mm);
        for side in 0..2 {
            let pose = rig.cam_from_base(side).unwrap();
            let cam = rig.camera(side);
            let g = GreyView {
                data: imgs[side].data_bytes().unwrap(),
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
            let tip_px = cam.project(&pose.apply(&tipf.point_mm)).unwrap();
            let prev = cam
                .project(&pose.apply(&arc_point(&q, q.length_mm * 39.0 / 40.0)))
                .unwrap();
            let dir = (tip_px - prev).normalize();
            let mut best = 0.0f64;
            for k in 0..72 {
                let an = k as f64 / 72.0 * std::f64::consts::TAU;
                let rim = tipf.point_mm + (tipf.normal * an.cos() + tipf.binormal * an.sin()) * 6.0;
                let px = cam.project(&pose.apply(&rim)).unwrap();
                best = best.max((px - tip_px).dot(&dir));
            }
            let pred = tip_px + dir * best;
            match c.tip {
                Some(t) => {
                    let e = t - pred;
                    println!("th {th} ph {ph} side {side}: tip along {:+.2} px, across {:+.2} px (support {best:.1})", e.dot(&dir), e.x * dir.y - e.y * dir.x);
                }
                None => println!("th {th} ph {ph} side {side}: no tip"),
            }
        }
    }
}
