//! `rigd leds ...` as a person at the bench runs it.

use std::process::Command;

fn rigd(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_rigd"))
        .args(args)
        .env("RIGD_LOG", "error")
        .env_remove("RIGD_LEDS_PORT")
        .output()
        .expect("run rigd");
    let text = |b: Vec<u8>| String::from_utf8(b).expect("utf-8");
    (out.status.success(), text(out.stdout), text(out.stderr))
}

#[test]
fn sequence_against_the_simulated_controller() {
    let (ok, out, err) = rigd(&[
        "leds",
        "sequence",
        "--sim",
        "--exposure-ms",
        "2",
        "--settle-ms",
        "1",
    ]);
    assert!(ok, "{out}\n{err}");
    assert_eq!(
        out.lines().filter(|l| l.starts_with("step ")).count(),
        16,
        "{out}"
    );
    assert!(out.contains("completed: 16 steps"), "{out}");
}

#[test]
fn hello_against_the_simulated_controller() {
    let (ok, out, err) = rigd(&["leds", "hello", "--sim"]);
    assert!(ok, "{out}\n{err}");
    assert!(
        out.contains("board       simulator") && out.contains("LEDs        16"),
        "{out}"
    );
}

#[test]
fn a_missing_port_is_a_clear_error() {
    let (ok, _, err) = rigd(&["leds", "on", "3", "--port", "/dev/no-such-rig"]);
    assert!(!ok);
    assert!(
        err.contains("cannot open serial port /dev/no-such-rig"),
        "{err}"
    );
    assert!(err.contains("hint:"), "{err}");
}

#[test]
fn bad_arguments_are_refused() {
    let (ok, _, err) = rigd(&["leds", "sequence", "--sim", "--leds", "9-3"]);
    assert!(!ok);
    assert!(err.contains("runs backwards"), "{err}");
    let (ok, _, err) = rigd(&["leds", "hello", "--port", "usb:12:zz"]);
    assert!(!ok);
    assert!(err.contains("hex USB ID"), "{err}");
}
