use anyhow::Result;
use std::path::PathBuf;
use std::process::ExitCode;
use tendonscope::source::bag;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// A ROS 2 bag stored as MCAP.
    bag: PathBuf,
}

/// Lists a bag's topics: type, encoding, message count, rate.
pub fn run(a: Args) -> Result<ExitCode> {
    let (topics, stopped) = bag::inspect(&a.bag)?;
    println!(
        "{:<40} {:<34} {:<6} {:>8} {:>9}",
        "topic", "type", "enc.", "messages", "rate Hz"
    );
    for t in &topics {
        let rate = t
            .rate_hz()
            .map(|r| format!("{r:.1}"))
            .unwrap_or_else(|| "–".into());
        println!(
            "{:<40} {:<34} {:<6} {:>8} {:>9}",
            t.topic, t.schema, t.encoding, t.messages, rate
        );
    }
    if let Some(why) = stopped {
        println!("warning: the bag ends early ({why})");
    }
    Ok(ExitCode::SUCCESS)
}
