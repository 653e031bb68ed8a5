//! `vfd`: the virtual-fixture daemon.
//!
//! ```text
//! vfd run [scene.toml] [--rate HZ] [--mode hands-on|teleop] [--backend dense|clarabel]
//!         [--robot sim|kinematic] [--force-source sensor|servo_cf] [--prefix P]
//!         [--command-timeout S] [--lease-timeout S] [--measurement-timeout S]
//!         [--max-force N] [--max-deflection D] [--priority 1..99] [--cpu N]
//!         [--lock-memory] [--no-realtime] [--seed N] [--duration S] [--measure]
//!         [--record FILE.mcap | --no-record] [--foxglove [ADDR]] [--busy-wait]
//!         [--with-operator [--subject N] [--operator-time-limit S]]
//! vfd operator [scene.toml] [--mode hands-on|teleop] [--subject N] [--rate HZ]
//!         [--seed N] [--prefix P] [--time-limit S]
//! vfd check [scene.toml] [--seed N]
//! vfd export FILE.mcap --csv DIR
//! vfd replay FILE.mcap [--speed X] [--foxglove [ADDR]] [--stop-at-first]
//! ```
//!
//! The scene defaults to the bundled nasal phantom. `run` prints a live status line
//! and, on SIGINT/SIGTERM (or when `--duration` ends, or the operator it started
//! exits), holds the robot, publishes the last state and prints a summary. It
//! records to `recordings/<scene>-<mode>-<UTC time>.mcap` unless given `--record
//! FILE` or `--no-record`. See `docs/daemon.md`.

use std::io::{IsTerminal, Write};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::{Child, Command, ExitCode};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use vf_core::controller::{Controller, ControllerOptions};
use vf_core::scene::SceneReport;
use vf_daemon::daemon::{
    BackendKind, Daemon, DaemonConfig, ForceSource, HOLD_CODES, LIMITER_CODES, Mode, RunOutcome,
    SAFETY_CODES, SceneInfo, Summary, load_scenes, qp_backend_from_word,
};
use vf_daemon::operator::{OperatorConfig, run_operator};
use vf_daemon::rt::RtSettings;
use vf_daemon::view::DEFAULT_LIVE_ADDR;
use vf_daemon::wire::{HoldCode, LimiterCode, SafetyCode};

fn bundled_scene() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/scenes/nasal_phantom.toml"
    ))
}

/// A command-line error: the message, printed with the usage.
struct Usage(String);

fn value<'a>(it: &mut impl Iterator<Item = &'a String>, flag: &str) -> Result<&'a str, Usage> {
    it.next()
        .map(String::as_str)
        .ok_or_else(|| Usage(format!("{flag} needs a value")))
}

fn number<T: std::str::FromStr>(s: &str, flag: &str) -> Result<T, Usage> {
    s.parse()
        .map_err(|_| Usage(format!("{flag}: '{s}' is not a valid number")))
}

fn mode(s: &str) -> Result<Mode, Usage> {
    Mode::from_word(s).ok_or_else(|| Usage(format!("--mode: hands-on or teleop, not '{s}'")))
}

/// Where `vfd run` records when not told: `recordings/<scene>-<mode>-<UTC time>.mcap`
/// under the current folder (recording is on unless `--no-record`, so that no run's
/// data is lost to a forgotten option).
fn run_recording_name(c: &DaemonConfig) -> PathBuf {
    let scene = c
        .scene
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("scene");
    let mode = c.mode.word();
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let stem = format!("{scene}-{mode}-{}", utc_stamp(secs));
    // Two runs started in the same second get -2, -3, ... (a recording is never
    // overwritten: the recorder refuses an existing file).
    (1..)
        .map(|n| {
            let name = if n == 1 {
                format!("{stem}.mcap")
            } else {
                format!("{stem}-{n}.mcap")
            };
            PathBuf::from("recordings").join(name)
        })
        .find(|p| !p.exists())
        .unwrap_or_else(|| PathBuf::from("recordings").join(format!("{stem}.mcap")))
}

/// `YYYYMMDDTHHMMSSZ` of a Unix time (s), in UTC (the proleptic Gregorian calendar,
/// from the day count by the civil-from-days algorithm).
fn utc_stamp(unix_s: u64) -> String {
    let days = (unix_s / 86_400) as i64;
    let rem = unix_s % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}{month:02}{day:02}T{:02}{:02}{:02}Z",
        rem / 3_600,
        rem / 60 % 60,
        rem % 60
    )
}

/// `--foxglove [ADDR]`'s address: the next argument when it parses as `IP:PORT` (a
/// scene or recording file does not), else [`DEFAULT_LIVE_ADDR`].
fn optional_addr<'a, I: Iterator<Item = &'a String>>(
    it: &mut std::iter::Peekable<I>,
) -> SocketAddr {
    let given = it.peek().and_then(|s| s.parse::<SocketAddr>().ok());
    if given.is_some() {
        it.next();
    }
    given.unwrap_or_else(|| {
        DEFAULT_LIVE_ADDR
            .parse()
            .expect("the default address parses")
    })
}

/// `vfd run`'s options.
struct RunArgs {
    config: DaemonConfig,
    with_operator: bool,
    subject: u32,
    operator_time_limit_s: f64,
}

fn parse_run(args: &[String]) -> Result<RunArgs, Usage> {
    let mut c = DaemonConfig::new(bundled_scene());
    let mut with_operator = false;
    let mut subject = 9;
    let mut operator_time_limit_s = 300.0;
    let mut measure = false;
    let mut record = true;
    let mut it = args.iter().peekable();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--rate" => c.rate_hz = number(value(&mut it, a)?, a)?,
            "--mode" => c.mode = mode(value(&mut it, a)?)?,
            "--backend" => {
                let v = value(&mut it, a)?;
                c.qp_backend = qp_backend_from_word(v)
                    .ok_or_else(|| Usage(format!("--backend: dense or clarabel, not '{v}'")))?;
            }
            "--robot" => {
                let v = value(&mut it, a)?;
                c.backend = BackendKind::from_word(v)
                    .ok_or_else(|| Usage(format!("--robot: sim or kinematic, not '{v}'")))?;
            }
            "--force-source" => {
                let v = value(&mut it, a)?;
                c.force_source = ForceSource::from_word(v).ok_or_else(|| {
                    Usage(format!("--force-source: sensor or servo_cf, not '{v}'"))
                })?;
            }
            "--prefix" => c.prefix = Some(value(&mut it, a)?.to_owned()),
            "--command-timeout" => c.command_timeout_s = number(value(&mut it, a)?, a)?,
            "--lease-timeout" => c.lease_timeout_s = number(value(&mut it, a)?, a)?,
            "--measurement-timeout" => c.measurement_timeout_s = number(value(&mut it, a)?, a)?,
            "--max-force" => c.max_force_n = number(value(&mut it, a)?, a)?,
            "--max-deflection" => c.max_deflection = number(value(&mut it, a)?, a)?,
            "--priority" => c.rt.priority = Some(number(value(&mut it, a)?, a)?),
            "--cpu" => c.rt.cpu = Some(number(value(&mut it, a)?, a)?),
            "--lock-memory" => c.rt.lock_memory = true,
            "--no-realtime" => c.rt = RtSettings::default(),
            "--busy-wait" => c.busy_wait = true,
            "--seed" => c.seed = number(value(&mut it, a)?, a)?,
            "--duration" => c.duration_s = Some(number(value(&mut it, a)?, a)?),
            "--measure" => measure = true,
            "--record" => c.record = Some(PathBuf::from(value(&mut it, a)?)),
            "--no-record" => record = false,
            "--foxglove" => c.foxglove = Some(optional_addr(&mut it)),
            "--with-operator" => with_operator = true,
            "--subject" => subject = number(value(&mut it, a)?, a)?,
            "--operator-time-limit" => operator_time_limit_s = number(value(&mut it, a)?, a)?,
            s if s.starts_with("--") => return Err(Usage(format!("unknown option {s}"))),
            s => c.scene = PathBuf::from(s),
        }
    }
    if subject > 9 {
        return Err(Usage(format!("--subject: 0..=9, not {subject}")));
    }
    if !record {
        c.record = None;
    } else if c.record.is_none() {
        c.record = Some(run_recording_name(&c));
    }
    if measure {
        // Every cycle of the run (10 minutes when no --duration), 4 bytes each.
        let seconds = c.duration_s.unwrap_or(600.0);
        c.measure_cycles = ((seconds * c.rate_hz).ceil() as usize).min(50_000_000);
    }
    Ok(RunArgs {
        config: c,
        with_operator,
        subject,
        operator_time_limit_s,
    })
}

fn parse_operator(args: &[String]) -> Result<OperatorConfig, Usage> {
    let mut c = OperatorConfig {
        scene: bundled_scene(),
        seed: 2005,
        rate_hz: 1000.0,
        mode: Mode::HandsOn,
        subject: 9,
        prefix: None,
        time_limit_s: 300.0,
    };
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--mode" => c.mode = mode(value(&mut it, a)?)?,
            "--subject" => c.subject = number(value(&mut it, a)?, a)?,
            "--rate" => c.rate_hz = number(value(&mut it, a)?, a)?,
            "--seed" => c.seed = number(value(&mut it, a)?, a)?,
            "--prefix" => c.prefix = Some(value(&mut it, a)?.to_owned()),
            "--time-limit" => c.time_limit_s = number(value(&mut it, a)?, a)?,
            s if s.starts_with("--") => return Err(Usage(format!("unknown option {s}"))),
            s => c.scene = PathBuf::from(s),
        }
    }
    if c.subject > 9 {
        return Err(Usage(format!("--subject: 0..=9, not {}", c.subject)));
    }
    if !(c.rate_hz.is_finite() && c.rate_hz > 0.0) {
        return Err(Usage(format!("--rate: must be > 0, not {}", c.rate_hz)));
    }
    Ok(c)
}

const USAGE: &str = "usage: vfd run [scene.toml] [options] | vfd operator [scene.toml] [options] | vfd check [scene.toml] | vfd export FILE.mcap --csv DIR | vfd replay FILE.mcap [--speed X] [--foxglove [ADDR]] (see docs/daemon.md)";

fn main() -> ExitCode {
    // iceoryx2 warns once per process that it found no config file and uses its
    // defaults, which is what vfd wants; IOX2_LOG_LEVEL still overrides.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some((command, rest)) = args.split_first() else {
        eprintln!("{USAGE}");
        return ExitCode::from(2);
    };
    let result = match command.as_str() {
        "run" => parse_run(rest).map(cmd_run),
        "operator" => parse_operator(rest).map(cmd_operator),
        "check" => parse_check(rest).map(|(scene, seed)| cmd_check(scene, seed)),
        "export" => parse_export(rest).map(|(file, dir)| cmd_export(&file, &dir)),
        "replay" => parse_replay(rest).map(|a| cmd_replay(&a)),
        "--help" | "-h" | "help" => {
            println!("{USAGE}");
            return ExitCode::SUCCESS;
        }
        other => Err(Usage(format!("unknown command '{other}'"))),
    };
    match result {
        Ok(code) => code,
        Err(Usage(message)) => {
            eprintln!("vfd: {message}\n{USAGE}");
            ExitCode::from(2)
        }
    }
}

/// `vfd replay`'s options.
struct ReplayArgs {
    file: PathBuf,
    options: vf_daemon::replay::ReplayOptions,
    foxglove: Option<SocketAddr>,
}

/// `vfd replay --foxglove`: the replayed records into a live Foxglove view of the
/// rebuilt scene.
struct LiveSink {
    addr: SocketAddr,
    publisher: Option<vf_daemon::view::LivePublisher>,
}

impl vf_daemon::replay::ReplaySink for LiveSink {
    fn scene(&mut self, scene: &vf_core::scene::Scene) -> Result<(), String> {
        let view = vf_daemon::view::SceneView::new(scene).map_err(|e| e.to_string())?;
        let p = vf_daemon::view::LivePublisher::start(self.addr, Arc::new(view))
            .map_err(|e| e.to_string())?;
        println!("  live Foxglove view on ws://{}", p.local_addr());
        self.publisher = Some(p);
        Ok(())
    }

    fn cycle(&mut self, record: &vf_daemon::daemon::Published) {
        if let Some(p) = &mut self.publisher {
            p.publish(&record.state);
        }
    }
}

fn parse_replay(args: &[String]) -> Result<ReplayArgs, Usage> {
    let mut file = None;
    let mut options = vf_daemon::replay::ReplayOptions::default();
    let mut foxglove = None;
    let mut it = args.iter().peekable();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--foxglove" => foxglove = Some(optional_addr(&mut it)),
            "--speed" => {
                let v: f64 = number(value(&mut it, a)?, a)?;
                if !(v.is_finite() && v > 0.0) {
                    return Err(Usage(format!("--speed: a positive factor, not {v}")));
                }
                options.speed = Some(v);
            }
            "--stop-at-first" => options.stop_at_first = true,
            s if s.starts_with("--") => return Err(Usage(format!("unknown option {s}"))),
            s => file = Some(PathBuf::from(s)),
        }
    }
    let file = file.ok_or_else(|| Usage("replay needs FILE.mcap".into()))?;
    if foxglove.is_some() && options.speed.is_none() {
        // A viewer follows the run as it happened, unless told otherwise.
        options.speed = Some(1.0);
    }
    Ok(ReplayArgs {
        file,
        options,
        foxglove,
    })
}

/// `vfd replay FILE.mcap`: exit 0 when every cycle is bit-identical, 1 when one
/// differs (the first is named), 3 when the file cannot be replayed.
fn cmd_replay(args: &ReplayArgs) -> ExitCode {
    use vf_daemon::replay::{Recording, replay};
    let recording = match Recording::open(&args.file) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("vfd replay: {e}");
            return ExitCode::from(3);
        }
    };
    println!(
        "{}: recorded at {} Hz ({} backend, {} robot, vfd {}); scene `{}`, {} files embedded",
        args.file.display(),
        recording.run.rate_hz,
        recording
            .run_metadata
            .get("qp_backend")
            .map_or("?", String::as_str),
        recording
            .run_metadata
            .get("robot")
            .map_or("?", String::as_str),
        recording.run.vfd_version,
        recording
            .scene_metadata
            .get("name")
            .map_or("?", String::as_str),
        recording.scene.files.len() + 1,
    );
    let result = match args.foxglove {
        Some(addr) => {
            let mut sink = LiveSink {
                addr,
                publisher: None,
            };
            let r = vf_daemon::replay::replay_into(&recording, &args.options, &mut sink);
            if let Some(p) = sink.publisher.take() {
                p.stop();
            }
            r
        }
        None => replay(&recording, &args.options, |_| {}),
    };
    let report = match result {
        Ok(r) => r,
        Err(e) => {
            eprintln!("vfd replay: {e}");
            return ExitCode::from(3);
        }
    };
    println!(
        "replayed {} of {} cycles ({:.1} s recorded{}) in {:.2} s ({:.0}x real time; scene and controller rebuilt in {:.2} s)",
        report.cycles,
        report.recorded,
        report.recorded_s,
        if report.complete {
            ""
        } else {
            "; an unfinished file, read to its last complete chunk"
        },
        report.replay_s,
        report.speed(),
        report.setup_s
    );
    match &report.first {
        None => {
            println!("bit-identical: every compared field of every cycle");
            ExitCode::SUCCESS
        }
        Some(d) => {
            println!(
                "DIFFERENT: {} of {} cycles; the first is cycle {} (record {}, seq {}, t = {} ns): field {}: recorded {}, replayed {}",
                report.differing_cycles,
                report.cycles,
                d.cycle,
                d.index,
                d.seq,
                d.time_ns,
                d.field.field,
                d.field.recorded,
                d.field.replayed
            );
            ExitCode::from(1)
        }
    }
}

fn parse_export(args: &[String]) -> Result<(PathBuf, PathBuf), Usage> {
    let mut file = None;
    let mut dir = None;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--csv" => dir = Some(PathBuf::from(value(&mut it, a)?)),
            s if s.starts_with("--") => return Err(Usage(format!("unknown option {s}"))),
            s => file = Some(PathBuf::from(s)),
        }
    }
    match (file, dir) {
        (Some(f), Some(d)) => Ok((f, d)),
        _ => Err(Usage("export needs FILE.mcap and --csv DIR".into())),
    }
}

/// `vfd export FILE.mcap --csv DIR`.
fn cmd_export(file: &std::path::Path, dir: &std::path::Path) -> ExitCode {
    match vf_daemon::record::export_csv(file, dir) {
        Ok(n) => {
            println!(
                "{}: {} cycles, {} constraint rows, {} events{} -> {}",
                file.display(),
                n.cycles,
                n.constraints,
                n.events,
                if n.complete {
                    ""
                } else {
                    " (an unfinished recording: read to its last complete chunk)"
                },
                dir.display()
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("vfd export: {e}");
            ExitCode::FAILURE
        }
    }
}

fn parse_check(args: &[String]) -> Result<(PathBuf, u64), Usage> {
    let mut scene = bundled_scene();
    let mut seed = 2005;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--seed" => seed = number(value(&mut it, a)?, a)?,
            s if s.starts_with("--") => return Err(Usage(format!("unknown option {s}"))),
            s => scene = PathBuf::from(s),
        }
    }
    Ok((scene, seed))
}

/// `vfd check`: the scene report, the simulated registration, the controller's set-up.
fn cmd_check(scene: PathBuf, seed: u64) -> ExitCode {
    let t0 = Instant::now();
    let scenes = match load_scenes(&scene, seed) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("vfd check: {e}");
            return ExitCode::FAILURE;
        }
    };
    println!(
        "loaded and registered in {:.1} ms",
        t0.elapsed().as_secs_f64() * 1e3
    );
    let report = match SceneReport::new(&scenes.truth) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("vfd check: {e}");
            return ExitCode::FAILURE;
        }
    };
    print!("{report}");
    let r = &scenes.registration;
    println!(
        "\nsimulated fiducial registration (seed {seed}, {} fiducials): FRE {:.3} mm RMS, TRE along the path {:.3} mm RMS (max {:.3} mm)",
        scenes.fiducials_ct.len(),
        r.fre_rms_m * 1e3,
        r.tre_path_rms_m * 1e3,
        r.tre_path_max_m * 1e3
    );
    match Controller::new(&scenes.control, ControllerOptions::default()) {
        Ok(_) => println!("controller: set up for the registered scene"),
        Err(e) => {
            println!("controller: {e}");
            return ExitCode::FAILURE;
        }
    }
    if report.ok() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(3)
    }
}

/// `vfd operator`.
fn cmd_operator(config: OperatorConfig) -> ExitCode {
    match run_operator(&config) {
        Ok(o) => {
            println!(
                "operator: finished after {:.2} s, {} states, path progress {:.1} %, {} re-attachments",
                o.elapsed_s,
                o.states,
                o.progress * 100.0,
                o.reconnects
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("vfd operator: {e}");
            ExitCode::FAILURE
        }
    }
}

fn spawn_operator(args: &RunArgs, prefix: &str) -> std::io::Result<Child> {
    let c = &args.config;
    let exe = std::env::current_exe()?;
    let mode = c.mode.word();
    Command::new(exe)
        .arg("operator")
        .arg(&c.scene)
        .args(["--mode", mode])
        .args(["--subject", &args.subject.to_string()])
        .args(["--rate", &c.rate_hz.to_string()])
        .args(["--seed", &c.seed.to_string()])
        .args(["--prefix", prefix])
        .args(["--time-limit", &args.operator_time_limit_s.to_string()])
        .spawn()
}

/// `vfd run`.
fn cmd_run(args: RunArgs) -> ExitCode {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        if let Err(e) = signal_hook::flag::register(signal, Arc::clone(&stop)) {
            eprintln!("vfd: cannot install the handler of signal {signal}: {e}");
            return ExitCode::FAILURE;
        }
    }
    if let Some(dir) = args.config.record.as_ref().and_then(|f| f.parent())
        && !dir.as_os_str().is_empty()
        && let Err(e) = std::fs::create_dir_all(dir)
    {
        eprintln!(
            "vfd run: cannot create the recording folder {}: {e}",
            dir.display()
        );
        return ExitCode::FAILURE;
    }
    let mut daemon = match Daemon::start(&args.config) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("vfd run: {e}");
            return ExitCode::FAILURE;
        }
    };
    print_header(daemon.info(), daemon.prefix(), &args.config);
    if let Some(addr) = daemon.foxglove_addr() {
        println!(
            "foxglove: live view on ws://{addr} (Foxglove WebSocket protocol, {})",
            vf_daemon::view::SUBPROTOCOLS.join(" or ")
        );
    }
    for w in daemon.rt_warnings() {
        eprintln!("vfd: warning: {w}");
    }
    let mut child = if args.with_operator {
        match spawn_operator(&args, daemon.prefix()) {
            Ok(c) => Some(c),
            Err(e) => {
                eprintln!("vfd run: cannot start the operator process: {e}");
                let _ = daemon.stop();
                return ExitCode::FAILURE;
            }
        }
    } else {
        None
    };
    let tty = std::io::stdout().is_terminal();
    let started = Instant::now();
    let mut rss = Rss::new();
    let mut last_print = Instant::now();
    let mut operator_status = None;
    while !stop.load(Ordering::Acquire) && !daemon.finished() {
        std::thread::sleep(Duration::from_millis(50));
        if let Some(c) = &mut child
            && let Ok(Some(status)) = c.try_wait()
        {
            operator_status = Some(status);
            break;
        }
        let every = if tty { 0.2 } else { 1.0 };
        if last_print.elapsed().as_secs_f64() >= every {
            last_print = Instant::now();
            rss.sample();
            let line = status_line(&daemon.summary(), started.elapsed().as_secs_f64());
            if tty {
                print!("\r{line}\x1b[K");
            } else {
                println!("{line}");
            }
            let _ = std::io::stdout().flush();
        }
    }
    if tty {
        println!();
    }
    // Stopped by a signal or by --duration before the operator finished: a clean
    // stop (exit 0), the operator is ended and said so.
    let mut operator_stopped = false;
    if let Some(mut c) = child.take()
        && operator_status.is_none()
    {
        let _ = c.kill();
        let _ = c.wait();
        operator_stopped = true;
    }
    rss.sample();
    let outcome = daemon.stop();
    print_summary(&outcome, started.elapsed().as_secs_f64());
    rss.print();
    if let Some(r) = &outcome.record {
        println!(
            "  recording: {} cycles to {} ({:.1} MiB), {} dropped{}",
            r.cycles,
            r.path.display(),
            r.bytes as f64 / (1024.0 * 1024.0),
            r.dropped,
            r.error
                .as_ref()
                .map_or(String::new(), |e| format!(", error: {e}"))
        );
    }
    if let Some(l) = &outcome.live {
        println!(
            "  foxglove: {} records published, {} dropped; {} clients served, {} refused, \
             {} messages dropped for slow clients",
            l.published, l.dropped, l.clients_served, l.clients_refused, l.messages_dropped
        );
    }
    if operator_stopped {
        println!("operator process: stopped with the daemon before it finished the path");
    }
    match operator_status {
        Some(s) if !s.success() => {
            println!("operator process: {s}");
            ExitCode::FAILURE
        }
        Some(_) => {
            println!("operator process: finished the path and exited");
            if outcome.summary.reached_end {
                ExitCode::SUCCESS
            } else {
                println!("the tip did NOT reach the end of the path");
                ExitCode::FAILURE
            }
        }
        None => ExitCode::SUCCESS,
    }
}

fn print_header(info: &SceneInfo, prefix: &str, c: &DaemonConfig) {
    println!(
        "vfd: scene `{}`, path {:.1} mm, simulated registration FRE {:.3} mm, TRE {:.3} mm",
        info.name,
        info.path_length_m * 1e3,
        info.fre_rms_m * 1e3,
        info.tre_path_rms_m * 1e3
    );
    for (name, tris) in &info.meshes {
        println!("  mesh {name}: {tris} triangles");
    }
    println!(
        "  {:?} robot, {:.0} Hz, {:?} mode, {:?} QP, services under '{prefix}'",
        c.backend, c.rate_hz, c.mode, c.qp_backend
    );
    match &c.record {
        Some(f) => println!(
            "  recording every cycle to {} (replay: vfd replay {0}; --no-record to turn off)",
            f.display()
        ),
        None => println!("  not recording (--no-record)"),
    }
}

fn code_name<T: Copy>(all: &[T], i: usize, name: impl Fn(T) -> &'static str) -> &'static str {
    all.get(i).map_or("?", |c| name(*c))
}

fn status_line(s: &Summary, elapsed_s: f64) -> String {
    let t = &s.timing;
    format!(
        "{elapsed_s:7.1} s  {:<8} {:<16} progress {:5.1} %  tip error {:6.3} mm  clearance {}  limiter {:<20}  cycle {:5.1} µs  overruns {}",
        s.operating_state.name(),
        s.safety.name(),
        s.progress * 100.0,
        s.tip_error_m * 1e3,
        if s.clearance_m.is_finite() {
            format!("{:6.3} mm", s.clearance_m * 1e3)
        } else {
            "  none   ".to_owned()
        },
        s.limiter.name(),
        s.compute_ns as f64 * 1e-3,
        t.overruns()
    )
}

/// Resident memory of this process, sampled by the main thread.
struct Rss {
    first: Option<u64>,
    last: u64,
    max: u64,
    samples: u64,
}

impl Rss {
    fn new() -> Self {
        Self {
            first: None,
            last: 0,
            max: 0,
            samples: 0,
        }
    }

    /// Resident bytes from `/proc/self/statm` (pages).
    fn read() -> Option<u64> {
        let text = std::fs::read_to_string("/proc/self/statm").ok()?;
        let pages: u64 = text.split_whitespace().nth(1)?.parse().ok()?;
        Some(pages * 4096)
    }

    fn sample(&mut self) {
        if let Some(b) = Self::read() {
            self.first.get_or_insert(b);
            self.last = b;
            self.max = self.max.max(b);
            self.samples += 1;
        }
    }

    fn print(&self) {
        let mb = |b: u64| b as f64 / (1024.0 * 1024.0);
        if let Some(first) = self.first {
            println!(
                "  resident memory: {:.1} MiB at the first sample, {:.1} MiB at the end, {:.1} MiB at most ({} samples)",
                mb(first),
                mb(self.last),
                mb(self.max),
                self.samples
            );
        }
    }
}

/// Exact percentile of sorted samples (nearest rank).
fn percentile(sorted: &[u32], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() as f64 * q).ceil() as usize).clamp(1, sorted.len()) - 1;
    f64::from(sorted[i])
}

fn print_summary(o: &RunOutcome, elapsed_s: f64) {
    let s = &o.summary;
    let t = &s.timing;
    println!("\nsummary after {elapsed_s:.1} s, {} cycles:", s.cycles);
    // Short of the end, the progress is rounded down (99.96 % must not print as the
    // 100.0 % of a tip that reached it).
    let (verdict, progress) = if s.reached_end {
        (
            "the tip reached the end",
            format!("{:.1}", s.max_progress * 100.0),
        )
    } else {
        let pct = (s.max_progress * 1e4).floor() / 100.0;
        ("the tip did not reach the end", format!("{pct:.2}"))
    };
    println!("  path: {verdict} (largest progress {progress} %)");
    if s.moving_cycles > 0 {
        println!(
            "  tip error to the registered path while moving: mean {:.3} mm, max {:.3} mm",
            s.sum_tip_error_m / s.moving_cycles as f64 * 1e3,
            s.max_tip_error_m * 1e3
        );
    }
    if s.min_clearance_m.is_finite() {
        println!(
            "  smallest clearance the controller saw: {:.3} mm",
            s.min_clearance_m * 1e3
        );
    }
    println!(
        "  simulator (ground truth): {} contacts, deepest penetration {:.3} mm",
        s.sim_contacts,
        s.sim_max_penetration_m * 1e3
    );
    println!("  what limited the motion (cycles):");
    for i in 0..LIMITER_CODES {
        if s.limiters[i] > 0 {
            println!(
                "    {:<22} {}",
                code_name(LimiterCode::ALL, i, LimiterCode::name),
                s.limiters[i]
            );
        }
    }
    for i in 1..HOLD_CODES {
        if s.holds[i] > 0 {
            println!(
                "      hold {:<17} {}",
                code_name(HoldCode::ALL, i, HoldCode::name),
                s.holds[i]
            );
        }
    }
    for i in 1..SAFETY_CODES {
        if s.safety_counts[i] > 0 {
            println!(
                "    daemon safety {:<16} {}",
                code_name(SafetyCode::ALL, i, SafetyCode::name),
                s.safety_counts[i]
            );
        }
    }
    let q = |p: f64| {
        t.compute()
            .quantile_ns(p)
            .map_or(f64::NAN, |v| v as f64 * 1e-3)
    };
    println!(
        "  cycle compute: median <= {:.0} µs, p99 <= {:.0} µs, max {:.1} µs (histogram bin edges)",
        q(0.5),
        q(0.99),
        t.worst_compute_ns() as f64 * 1e-3
    );
    if !o.compute_ns.is_empty() {
        let mut v = o.compute_ns.clone();
        v.sort_unstable();
        println!(
            "  cycle compute (measured, every cycle): median {:.1} µs, p99 {:.1} µs, p99.9 {:.1} µs, max {:.1} µs over {} cycles",
            percentile(&v, 0.5) * 1e-3,
            percentile(&v, 0.99) * 1e-3,
            percentile(&v, 0.999) * 1e-3,
            percentile(&v, 1.0) * 1e-3,
            v.len()
        );
    }
    let l = |p: f64| {
        t.lateness()
            .quantile_ns(p)
            .map_or(f64::NAN, |v| v as f64 * 1e-3)
    };
    println!(
        "  wake-up lateness: median <= {:.0} µs, p99 <= {:.0} µs, max {:.1} µs; overruns {} ({:.3} %), missed deadlines {}",
        l(0.5),
        l(0.99),
        t.worst_lateness_ns() as f64 * 1e-3,
        t.overruns(),
        t.overruns() as f64 / t.cycles().max(1) as f64 * 100.0,
        t.missed_deadlines()
    );
    println!(
        "  re-syncs {}, stale measurements {}, backend errors {}, records lost {}",
        s.resyncs, s.stale_reads, s.backend_errors, s.records_lost
    );
    println!(
        "  IO: {} states published ({} failed), {} commands received, {} requests served, {} leases expired",
        o.io.published,
        o.io.publish_errors,
        o.io.ports.commands_received,
        o.io.ports.requests_served,
        o.io.leases_expired
    );
}

#[cfg(test)]
mod tests {
    use super::utc_stamp;

    #[test]
    fn utc_stamps_match_known_dates() {
        assert_eq!(utc_stamp(0), "19700101T000000Z");
        // 2000-02-29 12:34:56 UTC (a leap day of a century leap year).
        assert_eq!(utc_stamp(951_827_696), "20000229T123456Z");
        // 2026-12-18 00:00:00 UTC.
        assert_eq!(utc_stamp(1_797_552_000), "20261218T000000Z");
    }
}
