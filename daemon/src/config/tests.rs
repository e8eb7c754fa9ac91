//! Precedence (file < environment < flags), defaults and the messages of bad values.

use std::collections::HashMap;

use clap::Parser;

use super::layer::{self, FILE_ONLY, Layer};
use super::*;

#[derive(Parser)]
struct Cmd {
    #[command(flatten)]
    serve: ServeArgs,
}

fn args(flags: &[&str]) -> ServeArgs {
    let mut v = vec!["rigd"];
    v.extend_from_slice(flags);
    Cmd::try_parse_from(v).unwrap().serve
}

fn resolve(flags: &[&str], env: &[(&str, &str)]) -> Result<Config, ConfigError> {
    let env: HashMap<String, String> = env
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    Config::resolve(&args(flags), &|k| env.get(k).cloned())
}

fn write(dir: &tempfile::TempDir, name: &str, text: &str) -> String {
    let p = dir.path().join(name);
    std::fs::write(&p, text).unwrap();
    p.display().to_string()
}

#[test]
fn defaults_are_the_documented_ones() {
    let c = resolve(&[], &[("HOME", "/home/op")]).unwrap();
    assert_eq!(c.listen.to_string(), "127.0.0.1:8080");
    assert_eq!(c.robot_listen.unwrap().to_string(), "127.0.0.1:9100");
    assert_eq!(c.data, PathBuf::from("/home/op/.local/share/rigd"));
    assert_eq!(
        (c.camera.clone(), c.lights.clone()),
        (CameraSpec::Sim, LedsSpec::Sim)
    );
    assert_eq!((c.queue_size, c.workers), (8, 1));
    assert_eq!(c.capture_timeout, Duration::from_secs(60));
    assert_eq!(
        (c.max_request_bytes, c.max_upload_bytes),
        (1 << 20, 256 << 20)
    );
    assert_eq!(c.min_free_bytes, 512 << 20);
    assert_eq!((c.token.clone(), c.model.clone()), (None, None));
    assert!(c.warnings().is_empty());
    let c = resolve(&[], &[("XDG_DATA_HOME", "/srv/x"), ("HOME", "/home/op")]).unwrap();
    assert_eq!(c.data, PathBuf::from("/srv/x/rigd"));
}

#[test]
fn file_then_environment_then_flags() {
    let d = tempfile::tempdir().unwrap();
    let file = write(
        &d,
        "rigd.toml",
        r#"
listen = "0.0.0.0:1000"
camera = "aravis:Basler-1"
lights = "serial:/dev/ttyACM0"
queue_size = 3
capture_timeout = "90s"
max_upload_bytes = "64 MiB"
min_free_bytes = "2 GiB"
robot_listen = "off"
token = "0123456789abcdef-file"
"#,
    );
    let env = [
        ("RIGD_LISTEN", "127.0.0.1:2000"),
        ("RIGD_QUEUE_SIZE", "5"),
        ("RIGD_TOKEN", "0123456789abcdef-env"),
        ("RIGD_MIN_FREE_BYTES", "0"),
    ];
    let flags = [
        "--config",
        file.as_str(),
        "--listen",
        "127.0.0.1:3000",
        "--camera",
        "v4l2",
    ];

    let c = resolve(&flags, &env).unwrap();
    assert_eq!(
        c.listen.to_string(),
        "127.0.0.1:3000",
        "a flag beats env and file"
    );
    assert_eq!(c.queue_size, 5, "env beats file");
    assert_eq!(c.camera, CameraSpec::V4l2 { device: None });
    assert_eq!(
        c.lights,
        LedsSpec::Serial("/dev/ttyACM0".into()),
        "file beats default"
    );
    assert_eq!(c.capture_timeout, Duration::from_secs(90));
    assert_eq!(c.max_upload_bytes, 64 << 20);
    assert_eq!(c.min_free_bytes, 0, "env beats file; 0 turns the check off");
    assert_eq!(c.robot_listen, None);
    assert_eq!(c.token.as_deref(), Some("0123456789abcdef-env"));

    let c = resolve(&["--config", &file], &env).unwrap();
    assert_eq!(c.listen.to_string(), "127.0.0.1:2000", "env beats file");
    let c = resolve(&["--config", &file], &[]).unwrap();
    assert_eq!(c.listen.to_string(), "0.0.0.0:1000");
    assert_eq!(
        c.camera,
        CameraSpec::Aravis {
            device: Some("Basler-1".into())
        }
    );
    assert_eq!(c.token.as_deref(), Some("0123456789abcdef-file"));

    // RIGD_CONFIG names the file when no flag does; the flag wins over it.
    let other = write(&d, "other.toml", "workers = 2\n");
    let c = resolve(&[], &[("RIGD_CONFIG", &file)]).unwrap();
    assert_eq!(c.queue_size, 3);
    let c = resolve(&["--config", &other], &[("RIGD_CONFIG", &file)]).unwrap();
    assert_eq!((c.queue_size, c.workers), (8, 2));
}

#[test]
fn a_token_file_is_read_and_trimmed() {
    let d = tempfile::tempdir().unwrap();
    let tok = write(&d, "token", "  s3cret-s3cret-s3cret\n");
    let c = resolve(
        &["--token-file", &tok],
        &[("RIGD_TOKEN", "another-token-of-16")],
    )
    .unwrap();
    assert_eq!(
        c.token.as_deref(),
        Some("s3cret-s3cret-s3cret"),
        "the flag beats env"
    );
    let short = write(&d, "short", "abc\n");
    let e = resolve(&["--token-file", &short], &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("short") && e.contains("at least 16"), "{e}");
    let e = resolve(&["--token-file", "/nonexistent/token"], &[])
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("/nonexistent/token: "), "{e}");
}

#[test]
fn bad_values_name_their_source() {
    let d = tempfile::tempdir().unwrap();
    let cases: [(&str, &str); 5] = [
        (
            "queue_size = 0\n",
            "rigd.toml: queue_size: 0 is outside 1..=1024",
        ),
        ("listn = \"127.0.0.1:1\"\n", "unknown field `listn`"),
        ("camera = \"usb\"\n", "unknown camera \"usb\""),
        ("capture_timeout = \"soon\"\n", "is not a duration"),
        ("workers = \"two\"\n", "invalid type"),
    ];
    for (text, needle) in cases {
        let f = write(&d, "rigd.toml", text);
        let e = resolve(&["--config", &f], &[]).unwrap_err().to_string();
        assert!(e.contains(needle), "{text:?}: {e}");
        assert!(e.contains("rigd.toml"), "{e}");
    }
    let f = write(&d, "rigd.toml", "queue_size = 4\n\nlights = \"serial\"\n");
    let e = resolve(&["--config", &f], &[]).unwrap_err().to_string();
    assert!(e.contains("line 3") && e.contains("needs a port"), "{e}");

    let e = resolve(&[], &[("RIGD_WORKERS", "lots")])
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("RIGD_WORKERS: \"lots\": "), "{e}");
    let e = resolve(&[], &[("RIGD_CAMERA", "usb")])
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("RIGD_CAMERA: unknown camera"), "{e}");
    let e = resolve(&[], &[("RIGD_LISTEN", "localhost")])
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("RIGD_LISTEN: \"localhost\""), "{e}");
    let e = resolve(&[], &[("RIGD_TOKEN", "short")])
        .unwrap_err()
        .to_string();
    assert_eq!(e, "RIGD_TOKEN: the token must be at least 16 characters");
    let e = resolve(&["--queue-size", "0"], &[])
        .unwrap_err()
        .to_string();
    assert_eq!(e, "--queue-size: 0 is outside 1..=1024");
    let e = resolve(&["--listen", "127.0.0.1:9100"], &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("also the HTTP address"), "{e}");
    let e = resolve(&[], &[("RIGD_CONFIG", "/nonexistent.toml")])
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("/nonexistent.toml: "), "{e}");

    // Flags are checked by clap with the same parsers.
    for (flags, needle) in [
        (&["--camera", "usb"][..], "unknown camera"),
        (&["--lights", "serial"][..], "needs a port"),
        (&["--listen", "8080"][..], "--listen"),
        (&["--capture-timeout", "forever"][..], "not a duration"),
        (&["--max-upload-bytes", "1 TB"][..], "unknown unit"),
    ] {
        let mut v = vec!["rigd"];
        v.extend_from_slice(flags);
        let e = Cmd::try_parse_from(v).err().expect("refused").to_string();
        assert!(e.contains(needle), "{flags:?}: {e}");
    }
}

#[test]
fn protected_reads_need_a_token() {
    let m = resolve(&["--protect-reads"], &[]).unwrap_err().to_string();
    assert!(
        m.starts_with("protect_reads: ") && m.contains("token"),
        "{m}"
    );
    let token = [("RIGD_TOKEN", "0123456789abcdef-env")];
    let c = resolve(&["--protect-reads"], &token).unwrap();
    assert!(c.protect_reads);
    assert!(!resolve(&[], &token).unwrap().protect_reads);
}

#[test]
fn open_addresses_without_a_token_are_refused_unless_allowed() {
    let e = resolve(&["--listen", "0.0.0.0:8080"], &[]).unwrap_err();
    let m = e.to_string();
    assert!(
        m.starts_with("listen: 0.0.0.0:8080 is reachable") && m.contains("allow_unauthenticated"),
        "{m}"
    );
    // With a token it starts; so it does when allowed, with a warning.
    let token = [("RIGD_TOKEN", "0123456789abcdef-env")];
    assert!(resolve(&["--listen", "0.0.0.0:8080"], &token).is_ok());
    let allowed = [("RIGD_ALLOW_UNAUTHENTICATED", "true")];
    assert!(resolve(&["--listen", "0.0.0.0:8080"], &allowed).is_ok());
    let c = resolve(
        &[
            "--listen",
            "0.0.0.0:8080",
            "--robot-listen",
            "10.0.0.5:9100",
            "--allow-unauthenticated",
        ],
        &[],
    )
    .unwrap();
    let w = c.warnings();
    assert_eq!(w.len(), 2, "{w:?}");
    assert!(w[0].contains("without a token"));
    assert!(w[1].contains("any address"), "{w:?}");
}

#[test]
fn the_example_configuration_holds_every_key_and_loads() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../deploy/rigd.toml");
    let text = std::fs::read_to_string(path).unwrap();
    for key in layer::keys() {
        let shown = |l: &str| {
            let l = l.trim_start_matches(['#', ' ']);
            l.starts_with(&format!("{key} =")) || l.starts_with(&format!("[{key}]"))
        };
        assert!(
            text.lines().any(shown),
            "deploy/rigd.toml does not show {key}"
        );
    }
    // With every commented example uncommented (where the key is not set already), the
    // file is still a valid configuration: the examples are real values.
    let key_of = |l: &str| l.split(" = ").next().unwrap_or("").to_owned();
    let active: Vec<String> = text
        .lines()
        .filter(|l| !l.starts_with('#') && l.contains(" = "))
        .map(key_of)
        .collect();
    let all: String = text
        .lines()
        .map(|l| match l.strip_prefix("# ") {
            Some(r) if r.contains(" = ") && !active.contains(&key_of(r)) => r,
            _ => l,
        })
        .map(|l| format!("{l}\n"))
        .collect();
    let layer = parse_file(&all, Path::new("rigd.toml")).unwrap();
    layer.check(&|k| k.to_owned()).unwrap();
    let c = resolve(&["--config", path], &[]).unwrap();
    assert_eq!(c.data, PathBuf::from("/var/lib/rigd"));
}

#[test]
fn solver_calibration_mask_and_the_gpio_table() {
    let c = resolve(&[], &[]).unwrap();
    assert_eq!(c.solver, SolverKind::Cnn);
    assert_eq!((c.calibration.clone(), c.mask.clone()), (None, None));
    assert_eq!(c.gpio, GpioConfig::default());

    let dir = tempfile::tempdir().unwrap();
    let f = write(
        &dir,
        "r.toml",
        "solver = \"robust\"\ncalibration = \"/etc/rigd/cal\"\nmask = \"auto\"\n\
         [gpio]\nleds = [2, 3]\ntrigger = 4\n",
    );
    let c = resolve(&["--config", &f], &[]).unwrap();
    assert_eq!(c.solver, SolverKind::Robust);
    assert_eq!(c.calibration, Some(PathBuf::from("/etc/rigd/cal")));
    assert_eq!(c.mask, Some(MaskSpec::Auto));
    assert_eq!(
        (c.gpio.leds.clone(), c.gpio.trigger, c.gpio.input),
        (vec![2, 3], Some(4), None)
    );

    // The environment beats the file, flags beat both.
    let c = resolve(
        &["--config", &f, "--mask", "/tmp/m.png"],
        &[("RIGD_SOLVER", "ls"), ("RIGD_MASK", "scene")],
    )
    .unwrap();
    assert_eq!(c.solver, SolverKind::Ls);
    assert_eq!(c.mask, Some(MaskSpec::File("/tmp/m.png".into())));

    let e = resolve(&[], &[("RIGD_SOLVER", "magic")])
        .unwrap_err()
        .to_string();
    assert!(e.contains("RIGD_SOLVER") && e.contains("magic"), "{e}");
    let f = write(&dir, "bad.toml", "[gpio]\nleds = [4, 4]\n");
    let e = resolve(&["--config", &f], &[]).unwrap_err().to_string();
    assert!(e.contains("gpio"), "{e}");
}

#[test]
fn the_inspection_table_enables_and_tunes_and_refuses_typos() {
    let c = resolve(&[], &[]).unwrap();
    assert!(!c.inspection.enabled);
    let dir = tempfile::tempdir().unwrap();
    let f = write(
        &dir,
        "i.toml",
        "[inspection]\nenabled = true\nthreshold = 4.0\nmin_area_px = 9\n",
    );
    let c = resolve(&["--config", &f], &[]).unwrap();
    assert!(c.inspection.enabled);
    assert_eq!(c.inspection.options.threshold, 4.0);
    assert_eq!(c.inspection.options.min_area_px, 9);
    assert_eq!(
        c.inspection.options.detrend_sigma_px,
        rig_solve::inspect::Options::default().detrend_sigma_px
    );
    for (text, word) in [
        ("[inspection]\nthreshhold = 4.0\n", "threshhold"),
        ("[inspection]\nenabled = \"yes\"\n", "enabled"),
        ("[inspection]\nthreshold = -1.0\n", "threshold"),
    ] {
        let f = write(&dir, "bad-i.toml", text);
        let e = resolve(&["--config", &f], &[]).unwrap_err().to_string();
        assert!(e.contains(word), "{text}: {e}");
    }
}

#[test]
fn the_sim_faults_table_sets_the_schedule_and_refuses_nonsense() {
    assert!(!resolve(&[], &[]).unwrap().sim_faults.any());
    let dir = tempfile::tempdir().unwrap();
    let f = write(
        &dir,
        "f.toml",
        "[sim_faults]\nseed = 3\nserial_every = \"2s\"\nunplug_every = \"1m\"\nunplug_for = \"250ms\"\n",
    );
    let c = resolve(&["--config", &f], &[]).unwrap().sim_faults;
    assert!(c.any());
    assert_eq!(
        (c.seed, c.serial_every, c.unplug_for, c.camera_every),
        (
            3,
            Some(Duration::from_secs(2)),
            Some(Duration::from_millis(250)),
            None
        )
    );
    for (text, word) in [
        ("[sim_faults]\nserial_every = \"1ms\"\n", "serial_every"),
        ("[sim_faults]\ncamera_hang = \"2h\"\n", "camera_hang"),
        ("[sim_faults]\nunplug = \"1s\"\n", "unplug"),
    ] {
        let f = write(&dir, "bad-f.toml", text);
        let e = resolve(&["--config", &f], &[]).unwrap_err().to_string();
        assert!(e.contains(word), "{text}: {e}");
    }
}

#[test]
fn the_sim_camera_table_picks_a_pinhole_and_refuses_nonsense() {
    use crate::hw::camera::sim::{Projection, SimCameraSettings};
    let c = resolve(&[], &[]).unwrap();
    assert_eq!(c.sim_camera, SimCameraSettings::default());
    assert_eq!(c.sim_camera.projection, Projection::Orthographic);
    let dir = tempfile::tempdir().unwrap();
    let f = write(
        &dir,
        "s.toml",
        "[sim_camera]\nprojection = \"pinhole\"\ndistance_mm = 110.0\nsize = 128\n",
    );
    let c = resolve(&["--config", &f], &[]).unwrap();
    assert_eq!(c.sim_camera.projection, Projection::Pinhole);
    assert_eq!(c.sim_camera.distance_mm, Some(110.0));
    assert_eq!(
        (c.sim_camera.size, c.sim_camera.focal_px),
        (Some(128), None)
    );
    for (text, word) in [
        ("[sim_camera]\nprojection = \"fisheye\"\n", "fisheye"),
        ("[sim_camera]\ndistance = 110.0\n", "distance"),
        ("[sim_camera]\ndistance_mm = -5.0\n", "distance_mm"),
        ("[sim_camera]\nfocal_px = 200.0\n", "pinhole"),
        ("[sim_camera]\nsize = 4\n", "size"),
    ] {
        let f = write(&dir, "bad-s.toml", text);
        let e = resolve(&["--config", &f], &[]).unwrap_err().to_string();
        assert!(e.contains(word), "{text}: {e}");
    }
}

#[test]
fn the_robot_table_lists_who_may_connect_and_refuses_nonsense() {
    let c = resolve(&[], &[]).unwrap();
    assert_eq!(c.robot.options(), crate::robot::RobotOptions::default());
    let dir = tempfile::tempdir().unwrap();
    let f = write(
        &dir,
        "r.toml",
        "robot_listen = \"0.0.0.0:9100\"\n[robot]\nallow = [\"10.0.0.5\", \"192.168.7.0/24\"]\n\
         max_connections = 2\nidle_timeout = \"5m\"\n",
    );
    let c = resolve(&["--config", &f], &[]).unwrap();
    let o = c.robot.options();
    assert_eq!(o.max_connections, 2);
    assert_eq!(o.idle_timeout, Duration::from_secs(300));
    let ip = |s: &str| s.parse::<std::net::IpAddr>().unwrap();
    assert!(crate::robot::allowed(&o.allow, ip("10.0.0.5")));
    assert!(crate::robot::allowed(&o.allow, ip("192.168.7.200")));
    assert!(crate::robot::allowed(&o.allow, ip("::ffff:192.168.7.9")));
    assert!(!crate::robot::allowed(&o.allow, ip("10.0.0.6")));
    assert!(!crate::robot::allowed(&o.allow, ip("127.0.0.1")));
    // An allow-list is the answer to the open robot port's warning.
    assert!(
        !c.warnings().iter().any(|w| w.contains("robot")),
        "{:?}",
        c.warnings()
    );
    let f = write(&dir, "open.toml", "robot_listen = \"0.0.0.0:9100\"\n");
    let open = resolve(&["--config", &f], &[]).unwrap();
    assert!(open.warnings().iter().any(|w| w.contains("[robot] allow")));
    for (text, word) in [
        ("[robot]\nallow = [\"robot-1\"]\n", "neither an address"),
        ("[robot]\nallow = \"10.0.0.5\"\n", "invalid type"),
        ("[robot]\nmax_connections = 0\n", "max_connections"),
        ("[robot]\nidle_timeout = \"10ms\"\n", "idle_timeout"),
        ("[robot]\nallowed = []\n", "allowed"),
    ] {
        let f = write(&dir, "bad-r.toml", text);
        let e = resolve(&["--config", &f], &[]).unwrap_err().to_string();
        assert!(e.contains(word), "{text}: {e}");
    }
}

#[test]
fn the_retention_table_sets_limits_and_refuses_nonsense() {
    let c = resolve(&[], &[]).unwrap();
    assert!(!c.retention.enabled(), "nothing is deleted unless asked");
    let dir = tempfile::tempdir().unwrap();
    let f = write(
        &dir,
        "k.toml",
        "[retention]\nmax_age = \"30days\"\nmax_captures = 5000\ninterval = \"1h\"\n",
    );
    let c = resolve(&["--config", &f], &[]).unwrap();
    assert_eq!(c.retention.max_age, Some(Duration::from_secs(30 * 86_400)));
    assert_eq!(c.retention.max_captures, Some(5000));
    assert_eq!(c.retention.interval, Some(Duration::from_secs(3600)));
    for (text, word) in [
        ("[retention]\nmax_captures = 0\n", "max_captures"),
        ("[retention]\nmax_age = \"forever\"\n", "not a duration"),
        ("[retention]\nkeep = 3\n", "keep"),
    ] {
        let f = write(&dir, "bad-k.toml", text);
        let e = resolve(&["--config", &f], &[]).unwrap_err().to_string();
        assert!(e.contains(word), "{text}: {e}");
    }
}

#[test]
fn the_remote_table_names_the_server_and_the_environment_gives_its_token() {
    assert_eq!(
        resolve(&[], &[]).unwrap().remote,
        None,
        "in-process unless asked"
    );
    let dir = tempfile::tempdir().unwrap();
    let f = write(
        &dir,
        "r.toml",
        "[remote]\nurl = \"https://gpu.example:8000\"\nmodel = \"ps\"\nversion = \"2\"\n\
         timeout = \"5s\"\nencoding = \"json\"\nfallback = \"robust\"\ntoken = \"from-file\"\n",
    );
    let c = resolve(&["--config", &f], &[]).unwrap();
    let r = c.remote.clone().unwrap();
    assert_eq!(r.fallback(), crate::infer::Fallback::Robust);
    let o = r.options().unwrap();
    assert_eq!(
        (o.url.as_str(), o.model.as_str(), o.version.as_deref()),
        ("https://gpu.example:8000", "ps", Some("2"))
    );
    assert_eq!(o.timeout, Duration::from_secs(5));
    assert_eq!(o.encoding, crate::infer::Encoding::Json);
    assert_eq!(o.token.as_deref(), Some("from-file"));
    // The environment's token wins over the file's.
    let c = resolve(&["--config", &f], &[("RIGD_REMOTE_TOKEN", "from-env")]).unwrap();
    assert_eq!(
        c.remote.unwrap().options().unwrap().token.as_deref(),
        Some("from-env")
    );
    // Defaults: the shipped model's name, 30 s, binary, the local network as fallback.
    let f = write(&dir, "d.toml", "[remote]\nurl = \"http://10.0.0.9:8000\"\n");
    let r = resolve(&["--config", &f], &[]).unwrap().remote.unwrap();
    let o = r.options().unwrap();
    assert_eq!(
        (o.model.as_str(), o.timeout),
        ("mtpscnn", Duration::from_secs(30))
    );
    assert_eq!(o.encoding, crate::infer::Encoding::Binary);
    assert_eq!(r.fallback(), crate::infer::Fallback::Local);
    for (text, word) in [
        ("[remote]\nmodel = \"m\"\n", "url"),
        ("[remote]\nurl = \"gpu:8000\"\n", "http://"),
        (
            "[remote]\nurl = \"http://a\"\ntimeout = \"1ms\"\n",
            "under 100ms",
        ),
        (
            "[remote]\nurl = \"http://a\"\nfallback = \"cloud\"\n",
            "cloud",
        ),
        (
            "[remote]\nurl = \"http://a\"\ntoken = \"t\"\ntoken_file = \"/t\"\n",
            "both",
        ),
        ("[remote]\nurl = \"http://a\"\nretries = 3\n", "retries"),
    ] {
        let f = write(&dir, "bad-remote.toml", text);
        let e = resolve(&["--config", &f], &[]).unwrap_err().to_string();
        assert!(e.contains(word), "{text}: {e}");
    }
    // A token file that is not there is an error when the server is set up.
    let f = write(
        &dir,
        "tf.toml",
        "[remote]\nurl = \"http://a\"\ntoken_file = \"/nonexistent/token\"\n",
    );
    let r = resolve(&["--config", &f], &[]).unwrap().remote.unwrap();
    assert!(format!("{:#}", r.options().unwrap_err()).contains("/nonexistent/token"));
}

#[test]
fn the_keys_are_layers_fields_and_the_docs_table_lists_each_once() {
    let keys = layer::keys();
    assert_eq!(keys.len(), 28, "{keys:?}");
    assert!(keys.contains(&"listen") && keys.contains(&"remote"));
    let doc = include_str!("../config.rs");
    let rows: Vec<&str> = doc
        .lines()
        .filter_map(|l| l.strip_prefix("//! | `"))
        .filter_map(|l| l.split('`').next())
        .map(|k| k.trim_matches(['[', ']']))
        .collect();
    let mut want: Vec<&str> = keys.to_vec();
    let mut got = rows.clone();
    // `token_file` and `token` are two rows, as they are two keys.
    want.sort_unstable();
    got.sort_unstable();
    assert_eq!(got, want, "config.rs's table and Layer's fields differ");
    for row in doc.lines().filter(|l| l.starts_with("//! | `")) {
        let key = row[7..].split('`').next().unwrap().trim_matches(['[', ']']);
        let env = layer::env_name(key);
        if !FILE_ONLY.contains(&key) {
            assert!(row.contains(&format!("`{env}`")), "{row}: not {env}");
        }
        if let Some(flag) = layer::flag_name(key) {
            assert!(row.contains(&format!("`{flag}`")), "{row}: not {flag}");
        }
    }
}

#[test]
fn every_flag_is_a_key_named_after_it() {
    use clap::CommandFactory;
    let cmd = Cmd::command();
    let mut flags: Vec<String> = cmd
        .get_arguments()
        .filter_map(|a| a.get_long())
        .filter(|l| *l != "config" && *l != "help")
        .map(|l| format!("--{l}"))
        .collect();
    let mut want: Vec<String> = layer::keys()
        .iter()
        .filter_map(|k| layer::flag_name(k))
        .collect();
    flags.sort();
    want.sort();
    assert_eq!(flags, want);
}

#[test]
fn every_keys_variable_and_flag_reach_its_field() {
    // A value no key takes: a variable that is read is either refused, naming itself, or
    // sets its field.
    for key in layer::keys().iter().filter(|k| !FILE_ONLY.contains(k)) {
        let var = layer::env_name(key);
        let env = |k: &str| (k == var).then(|| "\u{7f}not-a-value".to_owned());
        match Layer::from_env(&env) {
            Err(ConfigError::Invalid { origin, .. }) => assert_eq!(origin, var),
            Err(e) => panic!("{var}: {e}"),
            Ok(l) => assert_ne!(l, Layer::default(), "{var} is not read"),
        }
        // A flag with the first value it takes sets its field.
        let Some(flag) = layer::flag_name(key) else {
            continue;
        };
        let samples = [
            "",
            "1",
            "127.0.0.1:1",
            "1s",
            "1MiB",
            "ls",
            "auto",
            "sim",
            "x",
        ];
        let parsed = samples.iter().find_map(|v| {
            let argv = ["rigd", flag.as_str(), v];
            let argv = if v.is_empty() { &argv[..2] } else { &argv[..] };
            Cmd::try_parse_from(argv).ok()
        });
        let a = parsed.unwrap_or_else(|| panic!("{flag} takes none of {samples:?}"));
        assert_ne!(
            Layer::from_args(&a.serve),
            Layer::default(),
            "{flag} is not read"
        );
    }
}

#[test]
fn cnn_flips_from_file_environment_and_flag() {
    assert!(!resolve(&[], &[]).unwrap().cnn_flips);
    let d = tempfile::tempdir().unwrap();
    let file = write(&d, "rigd.toml", "cnn_flips = true\n");
    let c = resolve(&[], &[("RIGD_CONFIG", &file)]).unwrap();
    assert!(c.cnn_flips);
    let c = resolve(&[], &[("RIGD_CONFIG", &file), ("RIGD_CNN_FLIPS", "false")]).unwrap();
    assert!(!c.cnn_flips, "the environment wins over the file");
    assert!(resolve(&["--cnn-flips"], &[]).unwrap().cnn_flips);
    let e = resolve(&[], &[("RIGD_CNN_FLIPS", "yes please")]).unwrap_err();
    assert!(e.to_string().contains("RIGD_CNN_FLIPS"), "{e}");
}
