//! What several of the runtime's tests share.

use std::process::{Child, Command, Stdio};

/// Runs this test binary's ignored test `test` as a child process (with `envs` set) and returns it
/// once it printed READY.
pub fn child_when_ready(test: &str, envs: &[(&str, &str)]) -> Child {
    let exe = std::env::current_exe().unwrap_or_else(|e| panic!("{e}"));
    let mut child = Command::new(exe)
        .args(["--ignored", "--exact", test, "--nocapture"])
        .envs(envs.iter().copied())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("{e}"));
    let mut out = std::io::BufReader::new(child.stdout.take().unwrap_or_else(|| panic!("no stdout")));
    let mut line = String::new();
    while !line.contains("READY") {
        line.clear();
        if std::io::BufRead::read_line(&mut out, &mut line).unwrap_or(0) == 0 {
            panic!("the child ended before it was ready");
        }
    }
    child
}
