//! Command-line options the benchmark examples share.

use std::path::PathBuf;

/// Whether `--name` is among the arguments.
pub fn flag(args: &[String], name: &str) -> bool {
    args.iter().any(|a| a == name)
}

/// Ends the program on a bad option: its message, exit status 2.
fn refuse(message: String) -> ! {
    eprintln!("error: {message}");
    std::process::exit(2)
}

/// The value after `--name`, if the option is given (a missing value
/// refuses).
fn value<'a>(args: &'a [String], name: &str) -> Option<&'a str> {
    let at = args.iter().position(|a| a == name)?;
    match args.get(at + 1) {
        Some(v) => Some(v.as_str()),
        None => refuse(format!("{name} needs a value")),
    }
}

/// The directory after `--out`, or `default`; created (one that cannot be
/// refuses).
pub fn out_dir(args: &[String], default: &str) -> PathBuf {
    let out = PathBuf::from(value(args, "--out").unwrap_or(default));
    if let Err(e) = std::fs::create_dir_all(&out) {
        refuse(format!("cannot create the directory {}: {e}", out.display()));
    }
    out
}

/// The number after `--name`, or `default` (one that is not a number
/// refuses).
pub fn number(args: &[String], name: &str, default: usize) -> usize {
    match value(args, name) {
        None => default,
        Some(v) => v.parse().unwrap_or_else(|_| refuse(format!("{name} takes a whole number, got '{v}'"))),
    }
}

/// The comma-separated names after `--name`, each one of `known`, or `None`
/// where the option is not given (an unknown name refuses, naming those
/// known).
pub fn names(args: &[String], name: &str, known: &[&str]) -> Option<Vec<String>> {
    let list = value(args, name)?;
    let names: Vec<String> = list.split(',').map(str::to_string).collect();
    if let Some(bad) = names.iter().find(|n| !known.contains(&n.as_str())) {
        refuse(format!("{name}: unknown '{bad}', expected some of {}", known.join(",")));
    }
    Some(names)
}
