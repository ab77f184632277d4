//! Command-line options the benchmark examples share.

use std::path::PathBuf;

/// Whether `--name` is among the arguments.
pub fn flag(args: &[String], name: &str) -> bool {
    args.iter().any(|a| a == name)
}

/// The directory after `--out`, or `default`; created.
pub fn out_dir(args: &[String], default: &str) -> PathBuf {
    let out = args.iter().position(|a| a == "--out").and_then(|i| args.get(i + 1)).map_or(default, |s| s.as_str());
    let out = PathBuf::from(out);
    std::fs::create_dir_all(&out).unwrap_or_else(|e| panic!("cannot create {}: {e}", out.display()));
    out
}

/// The number after `--name`, or `default`.
pub fn number(args: &[String], name: &str, default: usize) -> usize {
    args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).and_then(|s| s.parse().ok()).unwrap_or(default)
}
