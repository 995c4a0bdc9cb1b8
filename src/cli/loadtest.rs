//! Load test of the WebSocket stream: N clients on loopback (some of them stalled,
//! never reading), per-client message rate, latency from `captured_unix_ms` to
//! receipt, and the server's resident memory over time; optionally with clients
//! posting a stereo pair to `/api/v1/frames` over and over, their answers timed.

use anyhow::{Context, Result};
use futures_util::StreamExt;
use std::process::ExitCode;
use std::time::{Duration, Instant};
use tendonscope::server::unix_ms;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[arg(long, default_value = "ws://127.0.0.1:8080/api/v1/stream")]
    url: String,
    #[arg(long, default_value_t = 20)]
    clients: usize,
    /// How many of the clients connect and then never read.
    #[arg(long, default_value_t = 0)]
    stalled: usize,
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Seconds ignored at the start (connections settling).
    #[arg(long, default_value_t = 1.0)]
    warmup: f64,
    /// PID of the server, to sample its resident memory (Linux /proc).
    #[arg(long)]
    server_pid: Option<u32>,
    #[arg(long)]
    json: bool,
    /// Also post this stereo pair (`LEFT,RIGHT` image files) to the frames route from
    /// `--uploaders` clients at once, each posting again as soon as it is answered.
    #[arg(long)]
    upload: Option<String>,
    #[arg(long, default_value_t = 20)]
    uploaders: usize,
    /// Each uploader posts once per this many ms, all at the same instants (bursts of
    /// `--uploaders` posts at once); 0: each posts again as soon as it is answered.
    #[arg(long, default_value_t = 0)]
    upload_interval_ms: u64,
    #[arg(long, default_value = "http://127.0.0.1:8080/api/v1/frames")]
    upload_url: String,
}

/// One client posting the same pair until `until`, back to back or on the ticks of
/// `interval` (shared by every client: they post together): (HTTP status, ms to the
/// answer) per post; a post the server cut off mid-send counts as status 0.
async fn upload_loop(
    url: String,
    left: axum::body::Bytes,
    right: axum::body::Bytes,
    measure_from: Instant,
    until: Instant,
    interval: Option<Duration>,
) -> Vec<(u16, f64)> {
    let client = reqwest::Client::new();
    let mut out = Vec::new();
    let mut ticks = interval.map(|d| {
        let mut t = tokio::time::interval_at(measure_from.into(), d);
        // A slow answer skips ticks rather than bunching posts: the clients stay in step.
        t.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        t
    });
    while Instant::now() < until {
        if let Some(t) = ticks.as_mut() {
            t.tick().await;
            if Instant::now() >= until {
                break;
            }
        }
        let form = reqwest::multipart::Form::new()
            .part(
                "left",
                reqwest::multipart::Part::stream(left.clone()).file_name("left.png"),
            )
            .part(
                "right",
                reqwest::multipart::Part::stream(right.clone()).file_name("right.png"),
            );
        let t0 = Instant::now();
        let status = match client.post(&url).multipart(form).send().await {
            Ok(r) => {
                let s = r.status().as_u16();
                let _ = r.bytes().await;
                s
            }
            Err(_) => 0,
        };
        if t0 >= measure_from {
            out.push((status, t0.elapsed().as_secs_f64() * 1e3));
        }
    }
    out
}

fn rss_kib(pid: u32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    s.lines()
        .find(|l| l.starts_with("VmRSS:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
}

pub fn run(a: Args) -> Result<ExitCode> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    rt.block_on(async move {
        let start = Instant::now();
        let until = start + Duration::from_secs_f64(a.seconds + a.warmup);
        let measure_from = start + Duration::from_secs_f64(a.warmup);
        let mut tasks = Vec::new();
        let mut stalled = Vec::new();
        for i in 0..a.clients {
            let (ws, _) = tokio_tungstenite::connect_async_with_config(&a.url, None, true).await.with_context(|| format!("client {i}: cannot connect to {}", a.url))?;
            if i < a.stalled {
                stalled.push(ws); // held open, never read
                continue;
            }
            tasks.push(tokio::spawn(async move {
                let (_, mut read) = ws.split();
                let (mut count, mut lat) = (0u64, Vec::new());
                while let Ok(Some(msg)) = tokio::time::timeout_at(until.into(), read.next()).await {
                    let Ok(msg) = msg else { break };
                    if Instant::now() < measure_from {
                        continue;
                    }
                    if let Ok(text) = msg.to_text() {
                        count += 1;
                        if let Some(c) = serde_json::from_str::<serde_json::Value>(text).ok().and_then(|v| v["captured_unix_ms"].as_f64()) {
                            lat.push(unix_ms() - c);
                        }
                    }
                }
                (count, lat)
            }));
        }
        let mut uploads = Vec::new();
        if let Some(spec) = &a.upload {
            let (l, r) = spec.split_once(',').context("--upload wants LEFT,RIGHT (two image files)")?;
            let left = axum::body::Bytes::from(std::fs::read(l).with_context(|| format!("--upload: cannot read {l}"))?);
            let right = axum::body::Bytes::from(std::fs::read(r).with_context(|| format!("--upload: cannot read {r}"))?);
            for _ in 0..a.uploaders {
                let interval = (a.upload_interval_ms > 0).then(|| Duration::from_millis(a.upload_interval_ms));
                uploads.push(tokio::spawn(upload_loop(a.upload_url.clone(), left.clone(), right.clone(), measure_from, until, interval)));
            }
        }
        let mut rss = Vec::new();
        while Instant::now() < until {
            if let Some(pid) = a.server_pid {
                if let Some(k) = rss_kib(pid) {
                    rss.push(k);
                }
            }
            tokio::time::sleep(Duration::from_secs(1)).await;
        }
        let mut rates = Vec::new();
        let mut lat = Vec::new();
        for t in tasks {
            let (c, l) = t.await?;
            rates.push(c as f64 / a.seconds);
            lat.extend(l);
        }
        drop(stalled);
        let mut posts = Vec::new();
        for u in uploads {
            posts.extend(u.await?);
        }
        let mut statuses = std::collections::BTreeMap::<u16, usize>::new();
        for (s, _) in &posts {
            *statuses.entry(*s).or_default() += 1;
        }
        let mut post_ms: Vec<f64> = posts.iter().map(|p| p.1).collect();
        post_ms.sort_by(f64::total_cmp);
        let pq = |p: f64| if post_ms.is_empty() { f64::NAN } else { post_ms[((post_ms.len() as f64 - 1.0) * p).round() as usize] };
        lat.sort_by(f64::total_cmp);
        let q = |p: f64| if lat.is_empty() { f64::NAN } else { lat[((lat.len() as f64 - 1.0) * p).round() as usize] };
        let min_rate = rates.iter().cloned().fold(f64::MAX, f64::min);
        let mean_rate = rates.iter().sum::<f64>() / rates.len().max(1) as f64;
        let report = serde_json::json!({
            "clients": a.clients, "stalled": a.stalled, "seconds": a.seconds,
            "min_rate_hz": min_rate, "mean_rate_hz": mean_rate,
            "latency_p50_ms": q(0.5), "latency_p99_ms": q(0.99), "latency_max_ms": q(1.0),
            "rss_kib_first": rss.first(), "rss_kib_last": rss.last(), "rss_kib_max": rss.iter().max(),
            "uploads": posts.len(), "upload_statuses": statuses,
            "upload_p50_ms": pq(0.5), "upload_p95_ms": pq(0.95), "upload_p99_ms": pq(0.99), "upload_max_ms": pq(1.0),
        });
        if a.json {
            println!("{report}");
        } else {
            println!("{} reading clients ({} stalled): rate min {:.1} Hz, mean {:.1} Hz; latency p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms", rates.len(), a.stalled, min_rate, mean_rate, q(0.5), q(0.99), q(1.0));
            if !posts.is_empty() {
                let counts: Vec<String> = statuses.iter().map(|(s, n)| if *s == 0 { format!("{n} cut off") } else { format!("{n} × {s}") }).collect();
                println!("{} uploads from {} clients ({}): answered p50 {:.2} ms, p95 {:.2} ms, p99 {:.2} ms, max {:.2} ms", posts.len(), a.uploaders, counts.join(", "), pq(0.5), pq(0.95), pq(0.99), pq(1.0));
            }
            if !rss.is_empty() {
                println!("server RSS: first {} KiB, last {} KiB, max {} KiB ({} samples)", rss[0], rss[rss.len() - 1], rss.iter().max().unwrap_or(&0), rss.len());
            }
        }
        Ok::<(), anyhow::Error>(())
    })?;
    Ok(ExitCode::SUCCESS)
}
