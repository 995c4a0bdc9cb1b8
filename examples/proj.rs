//! scratch: project the true and fitted axes of one frame (never commit)
use tendonscope::model::{arc_point, Configuration, Robot};
use tendonscope::vision::rig::{Rig, View};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let rec = std::path::Path::new(&a[1]);
    let frame: usize = a[2].parse().unwrap();
    let rig = Rig::load(rec.join("rig.yaml")).unwrap();
    let robot = Robot::from_yaml_str(
        &std::fs::read_to_string(rec.join("robot.yaml")).unwrap(),
        "r",
    )
    .unwrap();
    let truth = std::fs::read_to_string(rec.join("truth.csv")).unwrap();
    let row: Vec<f64> = truth
        .lines()
        .nth(frame + 1)
        .unwrap()
        .split(',')
        .map(|s| s.parse().unwrap())
        .collect();
    let qt = Configuration {
        theta_rad: row[2].to_radians(),
        phi_rad: row[3].to_radians(),
        length_mm: row[4],
    };
    let fitted: Option<Configuration> = a.get(3).map(|_| Configuration {
        theta_rad: a[3].parse::<f64>().unwrap().to_radians(),
        phi_rad: a[4].parse::<f64>().unwrap().to_radians(),
        length_mm: a[5].parse().unwrap(),
    });
    println!("radius_mm {}", robot.outer_radius_mm);
    for v in View::BOTH {
        for (name, q) in [("true", Some(qt)), ("fit", fitted)] {
            let Some(q) = q else { continue };
            let pts: Vec<String> = (0..=((q.length_mm + 10.0) as usize))
                .map(|s| {
                    let p = rig.project_base(v, &arc_point(&q, s as f64)).unwrap();
                    format!("{:.1},{:.1}", p.x, p.y)
                })
                .collect();
            let tip = rig.project_base(v, &arc_point(&q, q.length_mm)).unwrap();
            println!(
                "{:?} {} tip {:.1},{:.1} axis {}",
                v,
                name,
                tip.x,
                tip.y,
                pts.join(" ")
            );
        }
    }
}
