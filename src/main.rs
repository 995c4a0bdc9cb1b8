//! `tendonscope` command line: thin; every command parses its flags into a validated
//! configuration and calls the library.

use std::process::ExitCode;

mod cli;

fn main() -> ExitCode {
    match cli::run() {
        Ok(code) => code,
        Err(e) => {
            // One line on stderr, as INTERFACES.md promises; causes joined with ": ".
            let msg = e
                .chain()
                .map(|c| c.to_string())
                .collect::<Vec<_>>()
                .join(": ");
            eprintln!("tendonscope: error: {msg}");
            ExitCode::FAILURE
        }
    }
}
