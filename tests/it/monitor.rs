//! Alarms and smoothing on the bundled sweep, against what the truth says they must
//! be: the model's tensions at the true shapes cross 12 N where they cross it.

use crate::cli::bin;
use futures_util::StreamExt;
use std::time::Duration;
use tendonscope::model::{LoadModel, Robot, TendonLimits};
use tendonscope::server::ServiceOptions;
use tendonscope::source::recording::Recording;

const LIMIT_N: f64 = 12.0;

/// The sweep processed to JSON Lines with `extra` flags.
fn jsonl(extra: &[&str]) -> (Vec<serde_json::Value>, String) {
    let tmp = crate::scratch();
    let out = tmp.path().join("rows.jsonl");
    let o = bin()
        .args(["process", "fixtures/sweep", "--jsonl", "--out"])
        .arg(&out)
        .args(extra)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = std::fs::read_to_string(&out)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    (rows, String::from_utf8_lossy(&o.stdout).to_string())
}

/// Per tendon, the intervals (start, end) where the model's tension at the true
/// shape is above the limit.
fn true_crossings() -> Vec<Vec<(f64, f64)>> {
    let rec = Recording::open(crate::crate_path("fixtures/sweep")).unwrap();
    let robot = Robot::from_file(crate::crate_path("fixtures/sweep/robot.yaml"))
        .or_else(|_| Robot::from_file(crate::crate_path("calib/robot.yaml")))
        .unwrap();
    let model = LoadModel::new(robot);
    let truth = rec.truth.as_ref().unwrap();
    let mut out = vec![Vec::new(); model.tendons()];
    let mut open: Vec<Option<f64>> = vec![None; model.tendons()];
    for (f, q) in rec.frames.iter().zip(truth) {
        let t = model.tensions(&q.unwrap()).unwrap();
        for i in 0..t.len() {
            match (t[i] > LIMIT_N, open[i]) {
                (true, None) => open[i] = Some(f.time_s),
                (false, Some(s)) => {
                    out[i].push((s, f.time_s));
                    open[i] = None;
                }
                _ => {}
            }
        }
    }
    out
}

#[test]
fn sweep_alarms_raise_once_per_true_crossing_and_clear_after_it() {
    let crossings = true_crossings();
    // The sweep is built so: tendons 3 and 4 cross 12 N once each, 1 and 2 stay below.
    assert_eq!(
        crossings.iter().map(Vec::len).collect::<Vec<_>>(),
        vec![0, 0, 1, 1]
    );
    let (rows, summary) = jsonl(&["--max-tension-n", "12"]);
    let events: Vec<&serde_json::Value> = rows
        .iter()
        .filter_map(|r| r.get("alarm_events"))
        .flat_map(|e| e.as_array().unwrap())
        .collect();
    for (i, runs) in crossings.iter().enumerate() {
        let tendon = i as u64 + 1;
        let mine: Vec<_> = events.iter().filter(|e| e["tendon"] == tendon).collect();
        // One raise and one clear per crossing: no chatter.
        assert_eq!(mine.len(), 2 * runs.len(), "tendon {tendon}: {mine:?}");
        for (k, (start, end)) in runs.iter().enumerate() {
            let (raise, clear) = (mine[2 * k], mine[2 * k + 1]);
            assert_eq!(raise["event"], "raised");
            assert_eq!(clear["event"], "cleared");
            assert_eq!(raise["kind"], "max_tension");
            // Measured tensions are within ~0.2 N of the truth's, which changes at
            // 20–60 N/s here: the onset lands within 20 ms of the true crossing, the
            // clear (0.3 N of hysteresis) within 40 ms after the true return.
            let (r, c) = (
                raise["time_s"].as_f64().unwrap(),
                clear["time_s"].as_f64().unwrap(),
            );
            assert!(
                (r - start).abs() <= 0.02,
                "tendon {tendon}: raised at {r}, true {start}"
            );
            assert!(
                c >= end - 0.02 && c <= end + 0.04,
                "tendon {tendon}: cleared at {c}, true {end}"
            );
        }
    }
    // Between raise and clear every row lists the alarm, and no other row does.
    for r in &rows {
        let t = r["time_s"].as_f64().unwrap();
        let listed: Vec<u64> = r["alarms"]
            .as_array()
            .unwrap()
            .iter()
            .map(|a| a["tendon"].as_u64().unwrap())
            .collect();
        for tendon in [3u64, 4] {
            let raised = events
                .iter()
                .filter(|e| e["tendon"] == tendon)
                .map(|e| e["time_s"].as_f64().unwrap())
                .collect::<Vec<_>>();
            // Raised once confirmed (50 ms after onset), cleared once confirmed too.
            let within = t >= raised[0] + 0.05 - 1e-9 && t < raised[1] + 0.05 - 1e-9;
            assert_eq!(
                listed.contains(&tendon),
                within,
                "t {t}, tendon {tendon}: {listed:?}"
            );
        }
        assert!(listed.iter().all(|t| *t == 3 || *t == 4), "{listed:?}");
    }
    assert!(summary.contains("alarms: 2"), "{summary}");
    assert!(summary.contains("tendon 3 max_tension"), "{summary}");
}

/// RMS of |a − b| over rows where both are numbers.
fn rms_error(
    rows: &[serde_json::Value],
    truth: &[Vec<f64>],
    get: impl Fn(&serde_json::Value) -> Option<f64>,
    col: usize,
) -> f64 {
    let e: Vec<f64> = rows
        .iter()
        .zip(truth)
        .filter_map(|(r, t)| get(r).map(|v| (v - t[col]).powi(2)))
        .collect();
    (e.iter().sum::<f64>() / e.len() as f64).sqrt()
}

#[test]
fn smoothing_beats_the_raw_rows_and_leaves_them_raw() {
    let (raw, _) = jsonl(&[]);
    let (smooth, summary) = jsonl(&["--smooth"]);
    let truth = crate::numbers_csv("fixtures/sweep/truth.csv");
    // Raw numbers identical with and without smoothing.
    for (a, b) in raw.iter().zip(&smooth) {
        assert_eq!(a["theta_deg"], b["theta_deg"]);
        assert_eq!(a["length_mm"], b["length_mm"]);
        assert!(a.get("smoothed").is_none());
    }
    let measured = smooth.iter().filter(|r| r["status"] == "ok").count();
    let smoothed = smooth
        .iter()
        .filter(|r| r.get("smoothed").is_some())
        .count();
    assert_eq!(smoothed, measured);
    // truth.csv: frame, time_s, theta_deg, phi_deg, length_mm.
    let f = |v: &serde_json::Value| v.as_f64();
    let raw_theta = rms_error(&smooth, &truth, |r| f(&r["theta_deg"]), 2);
    let raw_len = rms_error(&smooth, &truth, |r| f(&r["length_mm"]), 4);
    let sm_theta = rms_error(
        &smooth,
        &truth,
        |r| r.get("smoothed").and_then(|s| f(&s["theta_deg"])),
        2,
    );
    let sm_len = rms_error(
        &smooth,
        &truth,
        |r| r.get("smoothed").and_then(|s| f(&s["length_mm"])),
        4,
    );
    // The sweep turns 90° in 0.5 s: a smoother that lagged would lose to the raw rows.
    assert!(
        sm_theta < raw_theta,
        "θ RMS smoothed {sm_theta:.3} vs raw {raw_theta:.3}"
    );
    assert!(
        sm_len < raw_len,
        "Lc RMS smoothed {sm_len:.3} vs raw {raw_len:.3}"
    );
    assert!(summary.contains("smoothed  RMS"), "{summary}");
}

#[test]
fn the_stream_carries_alarms_events_and_the_metrics_count_them() {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let robot = Robot::from_file(crate::crate_path("calib/robot.yaml")).unwrap();
        let limits = robot
            .limits
            .clone()
            .overridden(TendonLimits {
                max_tension_n: Some(LIMIT_N),
                ..Default::default()
            })
            .unwrap();
        let options = ServiceOptions {
            limits: Some(limits),
            ..Default::default()
        };
        let s = crate::replay_service("fixtures/sweep", options).await;
        // A 10 Hz client still gets every raise and clear.
        let url = format!("ws://{}/api/v1/stream?hz=10", s.addr);
        let (mut ws, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
        let (mut raised, mut cleared, mut listed) = (Vec::new(), Vec::new(), false);
        let until = tokio::time::Instant::now() + Duration::from_secs(30);
        while cleared.len() < 4 {
            let Ok(Some(Ok(m))) = tokio::time::timeout_at(until, ws.next()).await else {
                panic!("raised {raised:?}, cleared {cleared:?} before the stream stopped");
            };
            let v: serde_json::Value = serde_json::from_str(m.to_text().unwrap()).unwrap();
            match v["event"].as_str() {
                Some("raised") => raised.push(v["tendon"].as_u64().unwrap()),
                Some("cleared") => cleared.push(v["tendon"].as_u64().unwrap()),
                _ => listed |= !v["alarms"].as_array().unwrap().is_empty(),
            }
        }
        assert!(
            raised.iter().chain(&cleared).all(|t| *t == 3 || *t == 4),
            "{raised:?} {cleared:?}"
        );
        assert!(listed, "no frame message listed an active alarm");
        let metrics = reqwest::get(format!("http://{}/metrics", s.addr))
            .await
            .unwrap()
            .text()
            .await
            .unwrap();
        let value = |name: &str, tendon: u32| -> f64 {
            let key = format!("{name}{{tendon=\"{tendon}\",kind=\"max_tension\"}} ");
            let line = metrics
                .lines()
                .find(|l| l.starts_with(&key))
                .unwrap_or_else(|| panic!("{key} in {metrics}"));
            line[key.len()..].trim().parse().unwrap()
        };
        // The counter counts raises (never fewer than this client saw); tendons that
        // never reach the limit have a gauge and a counter at zero.
        for t in [3, 4] {
            let seen = raised.iter().filter(|x| **x == t as u64).count() as f64;
            assert!(value("tendonscope_alarms_total", t) >= seen, "{metrics}");
        }
        for t in [1, 2] {
            assert_eq!(value("tendonscope_alarms_total", t), 0.0);
            assert_eq!(value("tendonscope_alarms_active", t), 0.0);
        }
        s.shutdown().await.unwrap();
    });
}
