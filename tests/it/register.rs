//! Base-frame registration on rendered rest and bent recordings with a known base.

use nalgebra::{Rotation3, Vector3};
use tendonscope::model::{Configuration, LoadModel, Robot};
use tendonscope::pipeline::PipelineOptions;
use tendonscope::register::{register_base, BentFrames, RestLength};
use tendonscope::source::recording::{read_pairs, Recording};
use tendonscope::twin::recording::{write_recording, ImageFormat};
use tendonscope::twin::{Appearance, StereoRenderer};
use tendonscope::vision::rig::pose;
use tendonscope::vision::Rig;
use tendonscope::vision::StereoFrame;

fn record(
    dir: &std::path::Path,
    rig: &Rig,
    robot: &Robot,
    q: Configuration,
    seed: u64,
) -> Vec<StereoFrame> {
    let r = StereoRenderer::new(
        rig,
        robot,
        &Appearance {
            seed,
            ..Appearance::default()
        },
    )
    .unwrap();
    let frames: Vec<_> = (0..3).map(|i| (i as f64 / 200.0, Some(q))).collect();
    write_recording(dir, &r, robot, &frames, ImageFormat::Png, &|| {}).unwrap();
    read_pairs(&Recording::open(dir).unwrap(), usize::MAX)
}

/// The reported 1σ of the base point holds its error `dt_mm` within 3 (a
/// recording's frames share its edges' bias: without that the SD was a tenth of the
/// error on random looks) and stays small enough to be of use (under 1 mm).
fn assert_base_sd_holds(dt_mm: f64, sd_mm: f64) {
    eprintln!("base point {dt_mm:.3} mm off, SD {sd_mm:.3} mm");
    assert!(
        dt_mm <= 3.0 * sd_mm,
        "base point off by {dt_mm:.3} mm, SD {sd_mm:.3} mm"
    );
    assert!(sd_mm < 1.0, "SD {sd_mm:.3} mm");
}

#[test]
fn registers_the_rendered_base_frame() {
    let truth = Rig::load(crate::crate_path("calib/rig.yaml")).unwrap();
    let robot = Robot::paper(4);
    let scratch = crate::scratch();
    let tmp = scratch.path();
    let rest = record(
        &tmp.join("rest"),
        &truth,
        &robot,
        Configuration::from_degrees(0.0, 0.0, 160.0),
        31,
    );
    let model = LoadModel::new(robot.clone());
    let bent_q = model
        .no_slack(
            40f64.to_radians(),
            0.0,
            tendonscope::model::SlackRule::WorstCase,
        )
        .unwrap()
        .configuration;
    let bent = record(&tmp.join("bent"), &truth, &robot, bent_q, 32);
    // Tendon 2 pulled: a bend away from the cameras (their view is along base +y).
    let bent2_q = model
        .no_slack(
            40f64.to_radians(),
            std::f64::consts::FRAC_PI_2,
            tendonscope::model::SlackRule::WorstCase,
        )
        .unwrap()
        .configuration;
    let bent2 = record(&tmp.join("bent2"), &truth, &robot, bent2_q, 34);
    // Start 2 mm and 2° away from the truth.
    let t = truth.left_from_base.unwrap();
    let mut guess = truth.clone();
    let turn = Rotation3::from_euler_angles(0.02, -0.015, 0.025);
    guess.left_from_base = Some(pose(
        t.rotation.matrix() * turn.matrix(),
        t.translation.vector + Vector3::new(1.2, -1.0, 1.2),
    ));
    let bent = [
        BentFrames {
            frames: &bent,
            tendon: 1,
        },
        BentFrames {
            frames: &bent2,
            tendon: 2,
        },
    ];
    let reg = register_base(
        &guess,
        &robot,
        &rest,
        &bent,
        RestLength::Known,
        PipelineOptions::default(),
    )
    .unwrap();
    assert!(
        reg.converged,
        "still moving after {} iterations",
        reg.iterations
    );
    let got = reg.left_from_base;
    let dt = (got.translation.vector - t.translation.vector).norm();
    let ang = |a: Vector3<f64>, b: Vector3<f64>| a.dot(&b).clamp(-1.0, 1.0).acos().to_degrees();
    let dz = ang(
        got.rotation.matrix().column(2).into_owned(),
        t.rotation.matrix().column(2).into_owned(),
    );
    let dx = ang(
        got.rotation.matrix().column(0).into_owned(),
        t.rotation.matrix().column(0).into_owned(),
    );
    eprintln!("registration: base {dt:.3} mm, z axis {dz:.3}°, x axis {dx:.3}°; rest rms {:.3} px; bent {:?}", reg.rest_rms_px, reg.bent);
    assert!(dt < 0.5, "base point off by {dt} mm");
    assert_base_sd_holds(dt, reg.base_point_sd_mm);
    assert!(dz < 0.3, "rest axis off by {dz}°");
    // The rotation about the axis: the bend away from the cameras sees it sideways.
    assert!(dx < 0.3, "x axis off by {dx}°");
    let total = ((t.rotation.matrix().transpose() * got.rotation.matrix()).trace() - 1.0)
        .clamp(-2.0, 2.0)
        / 2.0;
    assert!(total.clamp(-1.0, 1.0).acos().to_degrees() < 0.3);
    assert!(reg.rest_rms_px < 1.0 && reg.bent.iter().all(|b| b.rms_px < 1.0));
}

#[test]
fn register_refuses_an_unbent_recording() {
    let truth = Rig::load(crate::crate_path("calib/rig.yaml")).unwrap();
    let robot = Robot::paper(4);
    let scratch = crate::scratch();
    let tmp = scratch.path();
    let rest = record(
        &tmp.join("rest"),
        &truth,
        &robot,
        Configuration::from_degrees(0.0, 0.0, 160.0),
        33,
    );
    let unbent = [BentFrames {
        frames: &rest,
        tendon: 1,
    }];
    let e = register_base(
        &truth,
        &robot,
        &rest,
        &unbent,
        RestLength::Known,
        PipelineOptions::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("bent"), "{e}");
    let mut none = truth.clone();
    none.left_from_base = None;
    assert!(register_base(
        &none,
        &robot,
        &rest,
        &unbent,
        RestLength::Known,
        PipelineOptions::default()
    )
    .unwrap_err()
    .to_string()
    .contains("base frame"));
}

/// A user with a straight frame only: `register-base` from the rest recording alone
/// finds the base point and the rest axis from a guess 3.7 mm beside the axis and
/// 1.4° tilted, and keeps the rotation about the axis as guessed (and says so).
#[test]
fn registers_point_and_axis_from_a_rest_recording_alone() {
    let truth = Rig::load(crate::crate_path("calib/rig.yaml")).unwrap();
    let robot = Robot::paper(4);
    let scratch = crate::scratch();
    let rest = record(
        &scratch.path().join("rest"),
        &truth,
        &robot,
        Configuration::from_degrees(0.0, 0.0, 160.0),
        41,
    );
    let t = truth.left_from_base.unwrap();
    let r = t.rotation.matrix();
    let tilt = Rotation3::from_axis_angle(&Vector3::x_axis(), 1.4f64.to_radians());
    let mut guess = truth.clone();
    // 3.7 mm along the base's x (beside the axis), then tilted about it.
    guess.left_from_base = Some(pose(
        tilt.matrix() * r,
        t.translation.vector + r * Vector3::new(3.7, 0.0, 0.0),
    ));
    let reg = register_base(
        &guess,
        &robot,
        &rest,
        &[],
        RestLength::Known,
        PipelineOptions::default(),
    )
    .unwrap();
    assert!(!reg.rotation_about_axis_measured);
    let got = reg.left_from_base;
    let dt = (got.translation.vector - t.translation.vector).norm();
    let z = |p: &tendonscope::vision::Pose| p.rotation.matrix().column(2).into_owned();
    let dz = z(&got).dot(&z(&t)).clamp(-1.0, 1.0).acos().to_degrees();
    eprintln!(
        "rest only: base {dt:.3} mm, axis {dz:.3}°, rest rms {:.3} px",
        reg.rest_rms_px
    );
    assert!(dt < 0.5, "base point off by {dt} mm");
    assert_base_sd_holds(dt, reg.base_point_sd_mm);
    assert!(dz < 0.3, "rest axis off by {dz}°");
    // About the axis: the guess's x direction, projected across the new axis, kept.
    let x = |p: &tendonscope::vision::Pose| p.rotation.matrix().column(0).into_owned();
    let gx = x(&guess.left_from_base.unwrap());
    let kept = (gx - z(&got) * gx.dot(&z(&got))).normalize();
    let turn = kept.dot(&x(&got)).clamp(-1.0, 1.0).acos().to_degrees();
    assert!(turn < 0.5, "rotation about the axis moved by {turn}°");
}

/// A cluttered look (drawn by `eval --seed 600`, look 6) whose rest tip lies on a
/// bright disc in the left view: through a base a fraction of a millimetre off, some
/// rest frames fail their fit, and their traced ends (the disc's far side) used to
/// pull the rest residual to 5–25 px and the registration was refused although the
/// frame found was right. Fitted frames alone now carry a recording.
#[test]
fn a_rest_tip_on_a_bright_patch_of_clutter_does_not_refuse_the_registration() {
    use tendonscope::twin::{Background, RigSpec};
    let look = Appearance {
        seed: 10734615299936077112,
        light_azimuth_deg: 38.56,
        light_elevation_deg: 16.90,
        brightness: 1.093,
        contrast: 0.779,
        noise_sigma: 2.987,
        blur_sigma_px: 0.638,
        background: Background::Cluttered,
        ..Appearance::default()
    };
    let rig = RigSpec {
        focal_px: 833.09,
        baseline_mm: 77.35,
        distance_mm: 499.06,
        view_azimuth_deg: 30.83,
        ..RigSpec::default()
    };
    // The eval's registered bases lie 0.05–0.3 mm from the renderer's.
    assert_registers_from_rough_guesses(&look, &rig, 0.5, 1.0);
}

/// A cluttered look (`eval --seed 603`, look 1) where through rough guesses the
/// trace loses the tube where it crosses bright clutter: in the rest recording at a
/// disc behind it, in the bend towards the cameras at a bar (left view) in every
/// frame. The frames the pipeline cannot fit used to give their traced ends, short
/// by 100–170 px: the fit slid the bend along itself (Lc 400–2600 mm), the model
/// left the images, and 5 guesses in 10 were refused (the frames kept were 3.5°
/// turned). Such frames now give their edges only, a bend whose end no frame read
/// keeps the rest length, and passes repeat while some recording has no frame
/// fitted.
#[test]
fn a_tube_lost_at_clutter_through_a_rough_guess_still_registers() {
    use tendonscope::twin::{Background, RigSpec};
    let look = Appearance {
        seed: 2926696588957681526,
        light_azimuth_deg: 233.123,
        light_elevation_deg: 40.877,
        brightness: 1.134,
        contrast: 0.614,
        noise_sigma: 3.629,
        blur_sigma_px: 0.910,
        background: Background::Cluttered,
        ..Appearance::default()
    };
    let rig = RigSpec {
        focal_px: 958.20,
        baseline_mm: 83.22,
        distance_mm: 470.83,
        view_azimuth_deg: 22.80,
        ..RigSpec::default()
    };
    // This look registers at the edge of what its frames allow: from the four
    // guesses below and twelve spread round a 2 mm sphere it landed 0.04–0.84 mm
    // and 0.3–6.8° off (median 0.30 mm, 0.93°) while two passes that fitted every
    // frame ended the registration; with passes until one moves the frame by less
    // than its own 1σ, 0.07–0.60 mm and 0.2–4.6° (median 0.33 mm, 0.75°). The
    // guess that lands worst changes with small changes to the fit, so the spread
    // is held, not each guess: every guess registers within 3 reported SDs, none
    // 0.7 mm off or more, the median within 0.4 mm and 0.8°.
    let sphere = (0..12).map(|i| {
        let z = 1.0 - 2.0 * (i as f64 + 0.5) / 12.0;
        let (s, c) = (i as f64 * 2.39996).sin_cos();
        Vector3::new(c, s, 0.0) * (1.0 - z * z).sqrt() * 2.0 + Vector3::new(0.0, 0.0, 2.0 * z)
    });
    let offsets: Vec<Vector3<f64>> = FOUR_GUESSES.into_iter().chain(sphere).collect();
    let got = register_from_rough_guesses(&look, &rig, &offsets);
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        0.5 * (v[v.len() / 2 - 1] + v[v.len() / 2])
    };
    let offset = median(got.iter().map(|g| g.offset_mm).collect());
    let turn = median(got.iter().map(|g| g.rotation_deg).collect());
    let worst = got.iter().map(|g| g.offset_mm).fold(0.0, f64::max);
    eprintln!("median {offset:.3} mm, {turn:.2}°; worst {worst:.3} mm");
    assert!(worst < 0.7, "a guess lands {worst:.3} mm off");
    assert!(offset < 0.4, "median base point {offset:.3} mm off");
    assert!(turn < 0.8, "median axes turned by {turn:.2}°");
}

/// The four rough guesses of [`assert_registers_from_rough_guesses`]: 2 mm off in
/// different directions.
const FOUR_GUESSES: [Vector3<f64>; 4] = [
    Vector3::new(2.0, 0.0, 0.0),
    Vector3::new(0.0, 0.0, -2.0),
    Vector3::new(-1.2, 1.2, 1.2),
    Vector3::new(0.0, -2.0, 0.0),
];

/// Where one registration from a rough guess put the base frame.
struct GuessResult {
    offset_mm: f64,
    rotation_deg: f64,
}

/// Renders a look's rest recording and its bends towards tendons 1 and 2 (40°,
/// three frames each, as `eval` does) and registers them from four guesses 2 mm
/// off in different directions, 1.4° tilted and turned ±20° about the axis: each
/// must land within `max_offset_mm` of the rendered base point, within three of
/// its reported SDs, and turn the axes by at most `max_rotation_deg`.
fn assert_registers_from_rough_guesses(
    look: &Appearance,
    rig: &tendonscope::twin::RigSpec,
    max_offset_mm: f64,
    max_rotation_deg: f64,
) {
    for (k, g) in register_from_rough_guesses(look, rig, &FOUR_GUESSES)
        .iter()
        .enumerate()
    {
        let (dt, rot) = (g.offset_mm, g.rotation_deg);
        assert!(dt < max_offset_mm, "guess {k}: base point off by {dt} mm");
        assert!(rot < max_rotation_deg, "guess {k}: axes turned by {rot}°");
    }
}

/// Renders the recordings as [`assert_registers_from_rough_guesses`] says and
/// registers them from guesses moved by `offsets` (1.4° tilted, turned ±20°
/// alternately): each must register, within three of its reported SDs.
fn register_from_rough_guesses(
    look: &Appearance,
    rig: &tendonscope::twin::RigSpec,
    offsets: &[Vector3<f64>],
) -> Vec<GuessResult> {
    let robot = Robot::paper(4);
    let model = LoadModel::new(robot.clone());
    let truth = rig.build();
    let scratch = crate::scratch();
    let record = |name: &str, q: Configuration| {
        let dir = scratch.path().join(name);
        std::fs::create_dir(&dir).unwrap();
        crate::render_frames(&dir, &truth, &robot, look, &[q; 3])
    };
    let bend = |phi: f64| {
        model
            .no_slack(
                40f64.to_radians(),
                phi,
                tendonscope::model::SlackRule::WorstCase,
            )
            .unwrap()
            .configuration
    };
    let rest = record(
        "rest",
        Configuration::from_degrees(0.0, 0.0, robot.length_mm),
    );
    let bent1 = record("bent1", bend(0.0));
    let bent2 = record("bent2", bend(std::f64::consts::FRAC_PI_2));
    let bent = [
        BentFrames {
            frames: &bent1,
            tendon: 1,
        },
        BentFrames {
            frames: &bent2,
            tendon: 2,
        },
    ];
    let t = truth.left_from_base.unwrap();
    let mut got = Vec::new();
    for (k, off) in offsets.iter().enumerate() {
        let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
        let tilt = Rotation3::from_axis_angle(&Vector3::x_axis(), 1.4f64.to_radians());
        let turn = Rotation3::from_axis_angle(&Vector3::z_axis(), sign * 20f64.to_radians());
        let mut guess = truth.clone();
        guess.left_from_base = Some(pose(
            tilt.matrix() * t.rotation.matrix() * turn.matrix(),
            t.translation.vector + off,
        ));
        let reg = register_base(
            &guess,
            &robot,
            &rest,
            &bent,
            RestLength::Known,
            PipelineOptions::default(),
        )
        .unwrap_or_else(|e| panic!("guess {k} ({off:?}): {e}"));
        let dt = (reg.left_from_base.translation.vector - t.translation.vector).norm();
        let rot = (reg.left_from_base.rotation.inverse() * t.rotation)
            .angle()
            .to_degrees();
        eprintln!(
            "guess {k}: base {dt:.3} mm (1σ {:.3}), axes {rot:.3}° off; rest median {:.2} px, ends {:.2} px",
            reg.base_point_sd_mm, reg.rest_median_px, reg.rest_tip_median_px
        );
        assert_base_sd_holds(dt, reg.base_point_sd_mm);
        got.push(GuessResult {
            offset_mm: dt,
            rotation_deg: rot,
        });
    }
    got
}

/// A bent recording without the tube (rendered without it: its traces follow the
/// shading below the mount, and the frame through every recording misses them by
/// 17 px) is left out, and said, when another bend remains; alone it is refused.
/// Before, it refused the whole registration.
#[test]
fn a_bend_that_does_not_fit_is_left_out_and_said() {
    let truth = Rig::load(crate::crate_path("calib/rig.yaml")).unwrap();
    let robot = Robot::paper(4);
    let scratch = crate::scratch();
    let tmp = scratch.path();
    let rest = record(
        &tmp.join("rest"),
        &truth,
        &robot,
        Configuration::from_degrees(0.0, 0.0, 160.0),
        41,
    );
    let bent_q = LoadModel::new(robot.clone())
        .no_slack(
            40f64.to_radians(),
            0.0,
            tendonscope::model::SlackRule::WorstCase,
        )
        .unwrap()
        .configuration;
    let bent = record(&tmp.join("bent"), &truth, &robot, bent_q, 42);
    let empty_dir = tmp.join("empty");
    let r = StereoRenderer::new(
        &truth,
        &robot,
        &Appearance {
            seed: 43,
            catheter: false,
            ..Appearance::default()
        },
    )
    .unwrap();
    let frames: Vec<_> = (0..3).map(|i| (i as f64 / 200.0, Some(bent_q))).collect();
    write_recording(&empty_dir, &r, &robot, &frames, ImageFormat::Png, &|| {}).unwrap();
    let empty = read_pairs(&Recording::open(&empty_dir).unwrap(), usize::MAX);
    let t = truth.left_from_base.unwrap();
    let mut guess = truth.clone();
    guess.left_from_base = Some(pose(
        t.rotation.matrix() * Rotation3::from_euler_angles(0.01, -0.01, 0.2).matrix(),
        t.translation.vector + Vector3::new(1.0, -1.0, 1.0),
    ));
    let both = [
        BentFrames {
            frames: &bent,
            tendon: 1,
        },
        BentFrames {
            frames: &empty,
            tendon: 2,
        },
    ];
    let reg = register_base(
        &guess,
        &robot,
        &rest,
        &both,
        RestLength::Known,
        PipelineOptions::default(),
    )
    .unwrap();
    assert_eq!(reg.bent.len(), 1);
    assert_eq!(reg.bent[0].tendon, 1);
    assert_eq!(reg.left_out.len(), 1, "{:?}", reg.left_out);
    assert!(reg.left_out[0].contains("tendon 2"), "{:?}", reg.left_out);
    let dt = (reg.left_from_base.translation.vector - t.translation.vector).norm();
    assert!(dt < 0.5, "base point off by {dt} mm");
    assert!(reg.left_out[0].contains("does not fit") || reg.left_out[0].contains("did not fit"));
    let alone = register_base(
        &guess,
        &robot,
        &rest,
        &both[1..],
        RestLength::Known,
        PipelineOptions::default(),
    );
    assert!(alone.is_err(), "registered through a bend without a tube");
}
