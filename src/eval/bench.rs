//! `tendonscope eval`: render recordings of randomised looks and rigs, register each
//! look's base from its own rest and bent recordings (as a user of a new rig must),
//! measure every frame through that base and through the renderer's true one, and
//! report the accuracy per look and overall.

use super::accuracy::{accuracy, Accuracy, Measurement};
use super::looks::{random_shape, Look};
use super::sight::{frame_sights, FrameSight, TipSight};
use crate::model::{arc_point, Configuration, LoadModel, Robot, SlackRule};
use crate::pipeline::{Pipeline, PipelineOptions};
use crate::register::{register_base, BentFrames, RestLength};
use crate::source::recording::{read_pairs, Recording};
use crate::twin::recording::{write_recording, ImageFormat};
use crate::twin::StereoRenderer;
use crate::vision::image::StereoFrame;
use crate::vision::rig::{pose, PoseExt, Rig, View};
use nalgebra::{Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Frames of each registration recording (rest, two bends), as in the tests.
const REGISTRATION_FRAMES: usize = 3;
/// The bends of the registration recordings (°).
const REGISTRATION_BEND_DEG: f64 = 40.0;
/// The rough base a user starts from: this far off (mm) in a random direction, the
/// axis tilted by this much (°), the rotation about it unknown.
const GUESS_OFFSET_MM: f64 = 2.0;
const GUESS_TILT_DEG: f64 = 1.4;
/// Frame rate of the rendered recordings (Hz).
const RATE_HZ: f64 = 200.0;

#[derive(Debug, Clone)]
pub struct EvalOptions {
    pub looks: usize,
    pub frames: usize,
    pub seed: u64,
    /// Keep the rendered recordings here (else a temporary folder).
    pub keep: Option<PathBuf>,
    /// How every look is measured and registered.
    pub pipeline: PipelineOptions,
    /// Render every look with uniform shading (`Appearance::flat_shading`): the same
    /// looks, rigs and shapes as without it, so what error is left is the
    /// geometry's and the ends', not the light's pull on the edges.
    pub flat_shading: bool,
    /// Render and measure only this look (0-based), drawn as in the full run: the
    /// same seed gives it the same light, rig, shapes and starting guess.
    pub only_look: Option<usize>,
}

#[derive(Debug, thiserror::Error)]
pub enum EvalRunError {
    #[error("render: {0}")]
    Render(#[from] crate::twin::RenderError),
    #[error("recording: {0}")]
    Write(#[from] crate::twin::recording::RecordingError),
    #[error("recording: {0}")]
    Read(#[from] crate::source::recording::RecordingError),
    #[error("{0}")]
    Setup(String),
}

/// One base's results on one look.
#[derive(Debug, Clone, Serialize)]
pub struct BaseResult {
    pub accuracy: Accuracy,
    /// Frames measured (`ok`) among those whose tip is in both images.
    pub measured_in_view: usize,
    /// Every frame's status, counted.
    pub statuses: BTreeMap<&'static str, usize>,
    /// The measured tips' errors along and across the left camera's line of sight.
    pub tip_sight: TipSight,
    #[serde(skip)]
    pub measurements: Vec<Measurement>,
    #[serde(skip)]
    pub sights: Vec<Option<FrameSight>>,
}

#[derive(Debug, Clone, Serialize)]
pub struct LookResult {
    pub index: usize,
    pub look: Look,
    /// Frames whose tip is in both images.
    pub in_view: usize,
    pub true_base: BaseResult,
    /// `None` where the registration failed (`registration_error` says why).
    pub registered: Option<BaseResult>,
    pub registration_error: Option<String>,
    /// Distance of the registered base point from the renderer's (mm).
    pub registered_base_offset_mm: Option<f64>,
    /// The registration's own 1σ of the base point (mm), to hold the offset against.
    pub registered_base_sd_mm: Option<f64>,
    /// Angle between the registered base axes and the renderer's (deg), and the
    /// registration's own 1σ of the axes' directions.
    pub registered_base_rotation_deg: Option<f64>,
    pub registered_base_rotation_sd_deg: Option<f64>,
    /// Bent recordings the registration left out, and why.
    pub registration_left_out: Vec<String>,
    #[serde(skip)]
    pub truth: Vec<Option<Configuration>>,
}

#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    pub seed: u64,
    pub frames_per_look: usize,
    pub looks: Vec<LookResult>,
    /// All looks' frames together.
    pub overall_true_base: Accuracy,
    pub overall_registered: Accuracy,
    pub overall_tip_sight_true_base: TipSight,
    pub overall_tip_sight_registered: TipSight,
    pub in_view: usize,
    pub measured_in_view_true_base: usize,
    pub measured_in_view_registered: usize,
}

/// The tip of `q` lies inside both images, clear of the border by the tube's imaged
/// radius and 2 px.
fn tip_in_view(rig: &Rig, robot: &Robot, q: &Configuration) -> bool {
    let tip = arc_point(q, q.length_mm);
    View::BOTH.into_iter().all(|v| {
        let (Ok(pose), Some(px)) = (rig.cam_from_base(v), rig.project_base(v, &tip)) else {
            return false;
        };
        let z = pose.apply(&tip).z;
        let m = 2.0 + robot.outer_radius_mm * rig.camera(v).fx() / z.max(1.0);
        px.x >= m
            && px.y >= m
            && px.x <= rig.image_width as f64 - m
            && px.y <= rig.image_height as f64 - m
    })
}

/// Renders `shapes` into `dir` and reads the pairs back.
fn record(
    dir: &Path,
    renderer: &StereoRenderer,
    robot: &Robot,
    shapes: &[Configuration],
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<StereoFrame>, EvalRunError> {
    let frames: Vec<_> = shapes
        .iter()
        .enumerate()
        .map(|(i, q)| (i as f64 / RATE_HZ, Some(*q)))
        .collect();
    write_recording(dir, renderer, robot, &frames, ImageFormat::Png, progress)?;
    Ok(read_pairs(&Recording::open(dir)?, usize::MAX))
}

fn measure(
    options: PipelineOptions,
    rig: &Rig,
    robot: &Robot,
    frames: &[StereoFrame],
    shapes: &[Configuration],
    in_view: &[bool],
) -> Result<BaseResult, EvalRunError> {
    let model = LoadModel::new(robot.clone());
    let pipe = Pipeline::new(rig.clone(), model.clone(), options)
        .map_err(|e| EvalRunError::Setup(e.to_string()))?;
    let estimates: Vec<_> = frames
        .par_iter()
        .map(|f| pipe.process(f.left.view(), f.right.view()))
        .collect();
    let mut statuses = BTreeMap::new();
    for e in &estimates {
        *statuses.entry(e.status.as_str()).or_default() += 1;
    }
    let measured: Vec<Measurement> = estimates.iter().map(Measurement::from).collect();
    let truth: Vec<Option<Configuration>> = shapes.iter().map(|q| Some(*q)).collect();
    let measured_in_view = measured
        .iter()
        .zip(in_view)
        .filter(|(m, v)| m.ok && **v)
        .count();
    let sights = frame_sights(rig, &truth, &measured);
    Ok(BaseResult {
        accuracy: accuracy(&model, &truth, &measured),
        measured_in_view,
        statuses,
        tip_sight: TipSight::of(&sights),
        measurements: measured,
        sights,
    })
}

/// The rough starting frame: the true one moved and tilted by a random amount and
/// turned about its axis by up to ±30° (the bent recordings set that rotation).
fn rough_guess(rig: &Rig, rng: &mut ChaCha8Rng) -> Option<Rig> {
    let truth = rig.left_from_base?;
    let dir = Vector3::new(
        rng.gen_range(-1.0..1.0),
        rng.gen_range(-1.0..1.0),
        rng.gen_range(-1.0..1.0),
    )
    .try_normalize(1e-9)
    .unwrap_or(Vector3::x());
    let tilt_axis = Vector3::new(rng.gen_range(-1.0..1.0), 0.0, rng.gen_range(-1.0..1.0))
        .try_normalize(1e-9)
        .unwrap_or(Vector3::x());
    let tilt = Rotation3::new(tilt_axis * GUESS_TILT_DEG.to_radians());
    let turn = Rotation3::new(Vector3::z() * rng.gen_range(-30f64..30.0).to_radians());
    let mut guess = rig.clone();
    guess.left_from_base = Some(pose(
        tilt.matrix() * truth.rotation.matrix() * turn.matrix(),
        truth.translation.vector + dir * GUESS_OFFSET_MM,
    ));
    Some(guess)
}

/// One look: its recordings, its registration, its measurements.
fn run_look(
    options: PipelineOptions,
    index: usize,
    look: Look,
    shapes: Vec<Configuration>,
    guess_rng: &mut ChaCha8Rng,
    robot: &Robot,
    dir: &Path,
    progress: &(dyn Fn() + Sync),
) -> Result<LookResult, EvalRunError> {
    let model = LoadModel::new(robot.clone());
    let rig = look.rig.build();
    let renderer = StereoRenderer::new(&rig, robot, &look.appearance)?;
    let frames = record(&dir.join("measure"), &renderer, robot, &shapes, progress)?;
    let in_view: Vec<bool> = shapes.iter().map(|q| tip_in_view(&rig, robot, q)).collect();
    let bend = |tendon: usize| -> Result<Configuration, EvalRunError> {
        model
            .no_slack(
                REGISTRATION_BEND_DEG.to_radians(),
                robot.tendon_angle_rad(tendon - 1),
                SlackRule::WorstCase,
            )
            .map(|n| n.configuration)
            .map_err(|e| EvalRunError::Setup(e.to_string()))
    };
    let rest_q = Configuration {
        theta_rad: 0.0,
        phi_rad: 0.0,
        length_mm: robot.length_mm,
    };
    let second = 1 + robot.tendons / 4;
    let n = REGISTRATION_FRAMES;
    let rest = record(
        &dir.join("rest"),
        &renderer,
        robot,
        &vec![rest_q; n],
        &|| {},
    )?;
    let bent1 = record(
        &dir.join("bent1"),
        &renderer,
        robot,
        &vec![bend(1)?; n],
        &|| {},
    )?;
    let bent2 = record(
        &dir.join("bent2"),
        &renderer,
        robot,
        &vec![bend(second)?; n],
        &|| {},
    )?;
    let true_base = measure(options, &rig, robot, &frames, &shapes, &in_view)?;
    let guess = rough_guess(&rig, guess_rng)
        .ok_or_else(|| EvalRunError::Setup("the rendered rig has no base frame".into()))?;
    // Beside the recordings, so that a look's registration can be run again from
    // where the benchmark started it (`register-base --rig guess-rig.yaml`).
    guess
        .save(dir.join("guess-rig.yaml"))
        .map_err(|e| EvalRunError::Setup(e.to_string()))?;
    let bent = [
        BentFrames {
            frames: &bent1,
            tendon: 1,
        },
        BentFrames {
            frames: &bent2,
            tendon: second,
        },
    ];
    let mut left_out = Vec::new();
    let (registered, registration_error, offset, sd, turn) =
        match register_base(&guess, robot, &rest, &bent, RestLength::Known, options) {
            Ok(reg) => {
                let mut r = rig.clone();
                r.left_from_base = Some(reg.left_from_base);
                r.base_covariance = Some(reg.base_covariance);
                // Beside the kept recordings, so that a look's frames can be
                // processed again as the benchmark measured them.
                r.save(dir.join("registered-rig.yaml"))
                    .map_err(|e| EvalRunError::Setup(e.to_string()))?;
                let offset = rig
                    .left_from_base
                    .map(|t| (t.translation.vector - reg.left_from_base.translation.vector).norm());
                let turn = rig.left_from_base.map(|t| {
                    (t.rotation.inverse() * reg.left_from_base.rotation)
                        .angle()
                        .to_degrees()
                });
                left_out = reg.left_out;
                (
                    Some(measure(options, &r, robot, &frames, &shapes, &in_view)?),
                    None,
                    offset,
                    Some(reg.base_point_sd_mm),
                    turn.map(|deg| (deg, reg.axes_sd_deg)),
                )
            }
            Err(e) => (None, Some(e.to_string()), None, None, None),
        };
    Ok(LookResult {
        index,
        look,
        in_view: in_view.iter().filter(|v| **v).count(),
        true_base,
        registered,
        registration_error,
        registered_base_offset_mm: offset,
        registered_base_sd_mm: sd,
        registered_base_rotation_deg: turn.map(|t| t.0),
        registered_base_rotation_sd_deg: turn.map(|t| t.1),
        registration_left_out: left_out,
        truth: shapes.iter().map(|q| Some(*q)).collect(),
    })
}

/// Runs the benchmark; `progress` is called once per measurement frame rendered.
pub fn run(
    robot: &Robot,
    opts: &EvalOptions,
    progress: &(dyn Fn() + Sync),
) -> Result<EvalReport, EvalRunError> {
    let model = LoadModel::new(robot.clone());
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let tmp;
    let root = match &opts.keep {
        Some(d) => d.clone(),
        None => {
            tmp = tempfile::tempdir().map_err(|e| EvalRunError::Setup(e.to_string()))?;
            tmp.path().to_path_buf()
        }
    };
    let mut looks = Vec::with_capacity(opts.looks);
    for k in 0..opts.looks {
        let mut look = Look::random(&mut rng);
        look.appearance.flat_shading |= opts.flat_shading;
        let shapes: Vec<Configuration> = std::iter::repeat_with(|| random_shape(&model, &mut rng))
            .flatten()
            .take(opts.frames)
            .collect();
        let mut guess_rng = ChaCha8Rng::seed_from_u64(rng.gen());
        if opts.only_look.is_some_and(|only| only != k) {
            continue;
        }
        let dir = root.join(format!("look-{k:02}"));
        looks.push(run_look(
            opts.pipeline,
            k,
            look,
            shapes,
            &mut guess_rng,
            robot,
            &dir,
            progress,
        )?);
    }
    Ok(summarise(robot, opts, looks))
}

/// The overall figures: every look's frames pooled.
fn summarise(robot: &Robot, opts: &EvalOptions, looks: Vec<LookResult>) -> EvalReport {
    let model = LoadModel::new(robot.clone());
    let pool = |pick: &dyn Fn(&LookResult) -> Option<&BaseResult>| {
        let (mut truth, mut measured) = (Vec::new(), Vec::new());
        for l in &looks {
            if let Some(b) = pick(l) {
                truth.extend(l.truth.iter().copied());
                measured.extend(b.measurements.iter().cloned());
            }
        }
        accuracy(&model, &truth, &measured)
    };
    let overall_true_base = pool(&|l| Some(&l.true_base));
    let overall_registered = pool(&|l| l.registered.as_ref());
    let sights = |pick: &dyn Fn(&LookResult) -> Option<&BaseResult>| {
        let all: Vec<Option<FrameSight>> = looks
            .iter()
            .filter_map(pick)
            .flat_map(|b| b.sights.iter().copied())
            .collect();
        TipSight::of(&all)
    };
    let overall_tip_sight_true_base = sights(&|l| Some(&l.true_base));
    let overall_tip_sight_registered = sights(&|l| l.registered.as_ref());
    EvalReport {
        seed: opts.seed,
        frames_per_look: opts.frames,
        in_view: looks.iter().map(|l| l.in_view).sum(),
        measured_in_view_true_base: looks.iter().map(|l| l.true_base.measured_in_view).sum(),
        measured_in_view_registered: looks
            .iter()
            .filter_map(|l| l.registered.as_ref())
            .map(|r| r.measured_in_view)
            .sum(),
        overall_true_base,
        overall_registered,
        overall_tip_sight_true_base,
        overall_tip_sight_registered,
        looks,
    }
}
