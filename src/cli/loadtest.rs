//! Load test of the WebSocket stream: N clients on loopback (some of them stalled,
//! never reading), per-client message rate, latency from `captured_unix_ms` to
//! receipt, and the server's resident memory over time.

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
        lat.sort_by(f64::total_cmp);
        let q = |p: f64| if lat.is_empty() { f64::NAN } else { lat[((lat.len() as f64 - 1.0) * p).round() as usize] };
        let min_rate = rates.iter().cloned().fold(f64::MAX, f64::min);
        let mean_rate = rates.iter().sum::<f64>() / rates.len().max(1) as f64;
        let report = serde_json::json!({
            "clients": a.clients, "stalled": a.stalled, "seconds": a.seconds,
            "min_rate_hz": min_rate, "mean_rate_hz": mean_rate,
            "latency_p50_ms": q(0.5), "latency_p99_ms": q(0.99), "latency_max_ms": q(1.0),
            "rss_kib_first": rss.first(), "rss_kib_last": rss.last(), "rss_kib_max": rss.iter().max(),
        });
        if a.json {
            println!("{report}");
        } else {
            println!("{} reading clients ({} stalled): rate min {:.1} Hz, mean {:.1} Hz; latency p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms", rates.len(), a.stalled, min_rate, mean_rate, q(0.5), q(0.99), q(1.0));
            if !rss.is_empty() {
                println!("server RSS: first {} KiB, last {} KiB, max {} KiB ({} samples)", rss[0], rss[rss.len() - 1], rss.iter().max().unwrap_or(&0), rss.len());
            }
        }
        Ok::<(), anyhow::Error>(())
    })?;
    Ok(ExitCode::SUCCESS)
}
