//! One integration-test binary (STYLE.md): modules per concern.

mod calibrate;
mod cli;
mod edges;
mod model;
mod pipeline;
mod register;
mod robot_file;
mod server;
mod twin;

/// Path of a file in the crate (tests run with the crate root as working directory).
pub fn crate_path(rel: &str) -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(rel)
}

/// A JSON array of numbers as a vector (panics, as a test should, on anything else).
pub fn f64s(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}
