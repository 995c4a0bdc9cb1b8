use tendonscope::model::*;
use tendonscope::pipeline::*;
use tendonscope::source::recording::*;
use tendonscope::vision::Rig;
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let rec = Recording::open(&a[1]).unwrap();
    let rig = Rig::load(format!("{}/rig.yaml", a[1])).unwrap();
    let pipe = Pipeline::new(
        rig,
        LoadModel::new(Robot::paper(4)),
        PipelineOptions::default(),
    )
    .unwrap();
    for f in a[2..].iter().map(|x| x.parse::<usize>().unwrap()) {
        let (l, r) = read_pair(&rec.frames[f]).unwrap();
        let q = rec.truth.as_ref().unwrap()[f].unwrap();
        let e = pipe.process((&l.0, l.1, l.2), (&r.0, r.1, r.2));
        let d = pipe
            .diagnose((&l.0, l.1, l.2), (&r.0, r.1, r.2), &q)
            .unwrap();
        let qe = Configuration::from_degrees(
            e.theta_deg.unwrap_or(0.0),
            e.phi_deg.unwrap_or(0.0),
            e.length_mm.unwrap_or(1.0),
        );
        let de = pipe
            .diagnose((&l.0, l.1, l.2), (&r.0, r.1, r.2), &qe)
            .unwrap();
        println!(
            "frame {f}: truth th {:.2} ph {:.1} L {:.2}; est th {:.2} L {:.2}",
            q.theta_deg(),
            q.phi_deg(),
            q.length_mm,
            e.theta_deg.unwrap_or(f64::NAN),
            e.length_mm.unwrap_or(f64::NAN)
        );
        println!(
            "   at truth: L edge rms {:.3} tip {:?} | R edge rms {:.3} tip {:?}",
            d[0].0, d[0].1, d[1].0, d[1].1
        );
        println!(
            "   at est  : L edge rms {:.3} tip {:?} | R edge rms {:.3} tip {:?}",
            de[0].0, de[0].1, de[1].0, de[1].1
        );
    }
}
