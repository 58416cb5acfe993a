//! Faults and hostile input through the built binary: counts beyond their limits, two processes on
//! one directory, what killed processes leave behind, damaged run files, and writes that fail.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use crate::common;
use crate::common::bbk;

fn fresh_dir(tag: &str) -> PathBuf {
    common::fresh_dir("faults", tag)
}

fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

/// Asserts that `output` is a refusal (exit code 2) and returns its message; `what` names the case.
fn refused(output: &Output, what: &str) -> String {
    let message = stderr(output);
    assert_eq!(output.status.code(), Some(2), "{what}: {message}");
    message
}

fn path(p: &Path) -> &str {
    p.to_str().expect("utf-8")
}

#[test]
fn counts_beyond_their_limits_are_refused_before_anything_is_written() {
    let out = fresh_dir("limits");
    let huge = u64::MAX;
    for command in [
        format!("experiment --env cartpole --methods random --episodes {huge}"),
        "experiment --env cartpole --methods random --episodes 1000000000000".into(),
        "experiment --env cartpole --methods random --runs 1000000000000".into(),
        format!("experiment --env cartpole --methods random --jobs {huge}"),
        // Within the episode limit, but more evaluations than a GP can hold.
        "experiment --env cartpole --methods behavior --episodes 20000".into(),
        "run --env cartpole --episodes 1000000000000".into(),
        "run --env cartpole --direct-budget 1000000000000".into(),
        format!("run --env cartpole --initial-points {huge}"),
    ] {
        let args: Vec<&str> = command.split_whitespace().collect();
        let mut argv = args.clone();
        argv.extend(["--quiet", "--out", path(&out)]);
        let started = Instant::now();
        let message = refused(&bbk(&argv), &format!("{args:?}"));
        assert!(message.contains("maximum"), "{args:?}: {message}");
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "{args:?} took {:?} to be refused",
            started.elapsed()
        );
        assert!(!out.exists(), "{args:?} wrote {}", out.display());
    }
}

#[test]
fn a_direct_volume_tolerance_outside_the_unit_interval_is_refused_naming_it() {
    let out = fresh_dir("vol-tol");
    for value in ["-0.5", "2", "NaN"] {
        let flag = format!("--direct-vol-tol={value}");
        let args = [
            "run",
            "--env",
            "cartpole",
            &flag,
            "--quiet",
            "--out",
            path(&out),
        ];
        let message = refused(&bbk(&args), value);
        assert!(message.contains("direct_vol_tol"), "{value}: {message}");
        assert!(!out.exists(), "{value} wrote {}", out.display());
    }
}

#[test]
fn the_worker_pool_is_sized_by_the_work_not_by_jobs() {
    let out = fresh_dir("jobs");
    let started = Instant::now();
    let output = bbk(&[
        "experiment",
        "--env",
        "cartpole",
        "--methods",
        "random",
        "--runs",
        "2",
        "--episodes",
        "3",
        "--jobs",
        "1024",
        "--quiet",
        "--out",
        path(&out),
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    // 1024 threads would take seconds to start and stop; two take nothing.
    assert!(
        started.elapsed() < Duration::from_secs(30),
        "{:?}",
        started.elapsed()
    );
}

/// Starts a long `bbk-cli experiment` on `out` and waits until it holds the directory.
fn start_long_experiment(out: &Path) -> std::process::Child {
    let child = Command::new(env!("CARGO_BIN_EXE_bbk-cli"))
        .args([
            "experiment",
            "--env",
            "acrobot",
            "--methods",
            "behavior",
            "--runs",
            "4",
            "--episodes",
            "400",
            "--jobs",
            "1",
            "--quiet",
            "--out",
            path(out),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("starts");
    let deadline = Instant::now() + Duration::from_secs(60);
    while !out.join("experiment.json").exists() {
        assert!(
            Instant::now() < deadline,
            "the experiment never wrote its configuration"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    child
}

#[test]
fn one_process_per_output_directory() {
    let out = fresh_dir("lock");
    let mut first = start_long_experiment(&out);
    // The same configuration, another configuration, and another configuration with --force: all
    // refused while the first runs, and nothing of the first is touched.
    for extra in [
        &["--methods", "behavior", "--runs", "4", "--episodes", "400"][..],
        &["--methods", "random", "--runs", "2", "--episodes", "5"][..],
        &[
            "--methods",
            "random",
            "--runs",
            "2",
            "--episodes",
            "5",
            "--force",
        ][..],
    ] {
        let mut argv = vec![
            "experiment",
            "--env",
            "acrobot",
            "--quiet",
            "--out",
            path(&out),
        ];
        argv.extend_from_slice(extra);
        let message = refused(&bbk(&argv), &format!("{extra:?}"));
        assert!(
            message.contains("is writing there") && message.contains(&first.id().to_string()),
            "{extra:?}: {message}"
        );
    }
    assert!(
        first.try_wait().expect("waits").is_none(),
        "the first experiment was disturbed"
    );
    // `bbk-cli run` on the same directory is refused the same way.
    let output = bbk(&[
        "run",
        "--env",
        "cartpole",
        "--episodes",
        "2",
        "--quiet",
        "--out",
        path(&out),
        "--force",
    ]);
    let message = refused(&output, "bbk-cli run");
    assert!(message.contains("is writing there"), "{message}");
    // A dead process holds nothing: after kill -9 the directory resumes.
    first.kill().expect("SIGKILL");
    first.wait().expect("reaped");
    let output = bbk(&[
        "experiment",
        "--env",
        "acrobot",
        "--methods",
        "random",
        "--runs",
        "2",
        "--episodes",
        "5",
        "--force",
        "--quiet",
        "--out",
        path(&out),
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    // Three experiments and a run refused beside a running experiment; the directory free after a kill.
    common::report_fault_cases("a second process on a directory in use", 5, 5);
}

#[test]
fn what_killed_processes_leave_behind_never_blocks_or_counts() {
    let args = |out: &Path| {
        vec![
            "experiment".to_string(),
            "--env".into(),
            "cartpole".into(),
            "--methods".into(),
            "random".into(),
            "--runs".into(),
            "2".into(),
            "--episodes".into(),
            "4".into(),
            "--quiet".into(),
            "--out".into(),
            path(out).into(),
        ]
    };
    let run = |out: &Path| {
        let argv = args(out);
        bbk(&argv.iter().map(String::as_str).collect::<Vec<_>>())
    };
    // Killed just before experiment.json was renamed: the directory holds the lock and a temporary
    // configuration (of a process id that no longer runs).
    let out = fresh_dir("unrenamed");
    std::fs::create_dir_all(&out).expect("created");
    std::fs::write(out.join(".bbk-lock"), "4000000\n").expect("written");
    std::fs::write(out.join(".experiment.json.bbk-tmp-4000000"), "{\"bbk_ver").expect("written");
    let output = run(&out);
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(!out.join(".experiment.json.bbk-tmp-4000000").exists());

    // Killed while writing run files: their temporaries are removed, never read as runs, and the
    // runs are done.
    let reference = fresh_dir("reference");
    assert!(run(&reference).status.success());
    let runs = out.join("runs/cartpole/random");
    std::fs::remove_file(runs.join("1.csv")).expect("removed");
    std::fs::write(runs.join(".1.csv.bbk-tmp-4000001"), "episode,return\n1,").expect("written");
    let output = run(&out);
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(!runs.join(".1.csv.bbk-tmp-4000001").exists());
    for run in ["0.csv", "1.csv"] {
        assert_eq!(
            std::fs::read(runs.join(run)).expect("run file"),
            std::fs::read(reference.join("runs/cartpole/random").join(run)).expect("run file"),
            "{run}"
        );
    }

    // A run file damaged from outside is kept aside and its run done again.
    std::fs::write(
        runs.join("0.csv"),
        "episode,return,length,terminated,best_return\n1,3",
    )
    .expect("written");
    let output = run(&out);
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(
        stderr(&output).contains("was damaged"),
        "{}",
        stderr(&output)
    );
    assert_eq!(
        std::fs::read(runs.join("0.csv")).expect("run file"),
        std::fs::read(reference.join("runs/cartpole/random/0.csv")).expect("run file")
    );
    assert!(runs.join("0.csv.damaged").exists());
    assert_eq!(
        std::fs::read(out.join("summary.csv")).expect("summary"),
        std::fs::read(reference.join("summary.csv")).expect("summary")
    );
    // An unrenamed configuration, a run file's temporary, a damaged run file.
    common::report_fault_cases(
        "what killed processes leave in an experiment directory",
        3,
        3,
    );
}

/// `bbk-cli args…` with a file-size limit of `kib` KiB (writes beyond it fail with EFBIG, the
/// signal it would raise ignored): a disk that fills up, without mounting one.
fn with_file_size_limit(kib: u64, args: &[&str]) -> Output {
    Command::new("bash")
        .arg("-c")
        .arg(format!("trap '' XFSZ; ulimit -f {kib}; exec \"$0\" \"$@\""))
        .arg(env!("CARGO_BIN_EXE_bbk-cli"))
        .args(args)
        .output()
        .expect("bash runs")
}

#[test]
fn a_write_error_stops_the_run_keeps_whole_files_and_still_reports() {
    let out = fresh_dir("full");
    let args = [
        "run",
        "--env",
        "cartpole",
        "--kernel",
        "se",
        "--episodes",
        "60",
        "--seed",
        "4",
        "--direct-budget",
        "100",
        "--quiet",
        "--out",
        path(&out),
    ];
    let output = with_file_size_limit(8, &args);
    assert_eq!(output.status.code(), Some(1), "{}", stderr(&output));
    let message = stderr(&output);
    assert!(message.contains("stopped"), "{message}");
    // The summary still reaches stdout.
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(stdout.contains("best return"), "{stdout}");
    // Every row of episodes.csv is whole, and the checkpoint is the last one written whole.
    let csv = std::fs::read_to_string(out.join("episodes.csv")).expect("episodes.csv");
    assert!(csv.ends_with('\n'), "torn last row: {csv:?}");
    let columns = csv.lines().next().expect("header").split(',').count();
    assert!(
        csv.lines().all(|l| l.split(',').count() == columns),
        "{csv}"
    );
    let rows = csv.lines().count() - 1;
    assert!(rows > 0 && rows < 60, "{rows} rows");
    // With room again, --resume finishes the run as if nothing had happened.
    let mut resume = args.to_vec();
    resume.push("--resume");
    let output = bbk(&resume);
    assert!(output.status.success(), "{}", stderr(&output));
    let whole = fresh_dir("full-reference");
    let mut reference = args.to_vec();
    let last = reference.len() - 1;
    reference[last] = path(&whole);
    assert!(bbk(&reference).status.success());
    assert_eq!(
        std::fs::read(out.join("episodes.csv")).expect("episodes.csv"),
        std::fs::read(whole.join("episodes.csv")).expect("episodes.csv")
    );
    common::report_fault_cases("a file-size limit under bbk-cli run", 1, 1);
}

#[test]
fn a_refused_out_leaves_no_directory_behind() {
    let out = fresh_dir("refused");
    let output = with_file_size_limit(
        0,
        &[
            "run",
            "--env",
            "cartpole",
            "--episodes",
            "2",
            "--quiet",
            "--out",
            path(&out),
        ],
    );
    refused(&output, "a full disk at the start");
    assert!(!out.exists(), "left {}", out.display());
    common::report_fault_cases("a refused --out", 1, 1);
}

/// Runs `sh -c script sh args…` in a private mount namespace, where it may mount a file system that
/// nobody else sees and that is gone when it ends. As root `unshare --mount` is enough; otherwise an
/// unprivileged user namespace provides the mount (`--map-root-user`).
fn in_private_mount_namespace(script: &str, args: &[&str]) -> Output {
    let mut last = None;
    for namespaces in [
        &["--mount"][..],
        &["--user", "--map-root-user", "--mount"][..],
    ] {
        let output = Command::new("unshare")
            .args(namespaces)
            .args(["--propagation", "private", "sh", "-c", script, "sh"])
            .args(args)
            .output()
            .expect("unshare (util-linux) runs");
        // 97: the mount failed; unshare's own failure: its message names it.
        let refused = output.status.code() == Some(97)
            || String::from_utf8_lossy(&output.stderr).starts_with("unshare:");
        if !refused {
            return output;
        }
        last = Some(output);
    }
    panic!(
        "this test mounts a small tmpfs and needs root or unprivileged user namespaces: {}",
        last.map(|o| stderr(&o)).unwrap_or_default()
    );
}

/// `bbk-cli args… --out DISK/out` with DISK a fresh tmpfs of `kib` KiB: a disk that fills up. What
/// the process left on it is copied to `keep` (absent if it left nothing).
fn on_small_disk(kib: u64, args: &[&str], keep: &Path) -> Output {
    let disk = fresh_dir("disk");
    std::fs::create_dir_all(&disk).expect("created");
    let script = r#"disk=$1 keep=$2 size=$3; shift 3
mount -t tmpfs -o "size=${size}k" bbk-full-disk "$disk" || exit 97
"$@" --out "$disk/out"; status=$?
if [ -e "$disk/out" ]; then cp -a "$disk/out" "$keep" || exit 98; fi
exit $status"#;
    let kib = kib.to_string();
    let mut argv = vec![
        path(&disk),
        path(keep),
        kib.as_str(),
        env!("CARGO_BIN_EXE_bbk-cli"),
    ];
    argv.extend_from_slice(args);
    in_private_mount_namespace(script, &argv)
}

/// The fault suite's full-disk part: `bbk-cli run --out` on tmpfs disks of growing size, so that the
/// disk fills at a different moment each time: before the configuration is written, while
/// `episodes.csv` grows, while a checkpoint is replaced, at the summary. Every case must leave whole
/// files, say what happened, print the summary once the search ran, and resume (with room again) to
/// the uninterrupted run's `episodes.csv`.
#[test]
fn a_disk_that_fills_at_any_moment_leaves_whole_files_that_resume() {
    let args = [
        "run",
        "--env",
        "cartpole",
        "--kernel",
        "se",
        "--episodes",
        "40",
        "--seed",
        "4",
        "--direct-budget",
        "100",
        "--quiet",
    ];
    let reference = fresh_dir("disk-reference");
    let mut argv = args.to_vec();
    argv.extend(["--out", path(&reference)]);
    assert!(bbk(&argv).status.success());
    let want = std::fs::read(reference.join("episodes.csv")).expect("episodes.csv");

    let sizes = [8, 12, 16, 20, 24, 32, 40, 48, 56, 64, 96];
    let (mut held, mut failed_at, mut exits) = (0, BTreeSet::new(), BTreeSet::new());
    for kib in sizes {
        let keep = fresh_dir("disk-kept");
        let output = on_small_disk(kib, &args, &keep);
        let message = stderr(&output);
        let stdout = String::from_utf8_lossy(&output.stdout).into_owned();
        let what = format!("{kib} KiB: exit {:?}: {message}", output.status.code());
        exits.insert(output.status.code());
        let ok = match output.status.code() {
            // Refused before the search: a message, and no directory left behind.
            Some(2) => !keep.exists() && !message.is_empty(),
            // Stopped by the full disk: says so, reports, and leaves whole files that resume.
            Some(1) | Some(0) => {
                if output.status.code() == Some(1) {
                    let file = ["episodes.csv", "checkpoint", "summary.json"]
                        .into_iter()
                        .find(|f| message.contains(f));
                    failed_at.insert(file.unwrap_or("elsewhere"));
                }
                let reported = stdout.contains("best return");
                let whole = common::files_are_whole(&keep);
                let mut resume = args.to_vec();
                resume.extend(["--out", path(&keep), "--resume"]);
                let resumed = bbk(&resume);
                let same = std::fs::read(keep.join("episodes.csv")).ok() == Some(want.clone());
                if !(reported && whole.is_ok() && resumed.status.success() && same) {
                    eprintln!(
                        "{what}\nreported {reported}, whole {whole:?}, resumed {}, same {same}",
                        stderr(&resumed)
                    );
                }
                (output.status.code() == Some(0) || message.contains("stopped"))
                    && reported
                    && whole.is_ok()
                    && resumed.status.success()
                    && same
            }
            _ => false,
        };
        if ok {
            held += 1;
        } else {
            eprintln!("did not hold: {what}");
        }
    }
    common::report_fault_cases("full disk (tmpfs) under bbk-cli run", held, sizes.len());
    assert_eq!(
        held,
        sizes.len(),
        "{held} of {} disk sizes held",
        sizes.len()
    );
    // The sizes cover a refused start, a search stopped by the full disk, and one that fits. The disk
    // fills at the checkpoint: rewritten whole after every episode, it needs room before the row
    // appended to episodes.csv does (that row's own path is `output.rs`'s
    // `a_row_torn_by_a_full_disk_is_cut_back_to_the_last_whole_row`).
    assert_eq!(
        exits,
        BTreeSet::from([Some(0), Some(1), Some(2)]),
        "{failed_at:?}"
    );
    assert!(
        failed_at.contains("checkpoint"),
        "the disk filled at {failed_at:?}"
    );
}

/// Two `bbk-cli experiment`s started at the same instant on one new directory, six times: one does the
/// work, the other finds it done or is refused because the first holds the directory. Nothing else.
#[test]
fn two_experiments_started_at_once_never_mix_or_fail_oddly() {
    let args = |out: &Path| {
        [
            "experiment",
            "--env",
            "cartpole",
            "--methods",
            "random",
            "--runs",
            "2",
            "--episodes",
            "4",
            "--quiet",
            "--out",
            path(out),
        ]
        .map(String::from)
    };
    let reference = fresh_dir("at-once-reference");
    let argv = args(&reference);
    assert!(bbk(&argv.each_ref().map(String::as_str)).status.success());
    let files = |dir: &Path| {
        [
            "summary.csv",
            "experiment.json",
            "runs/cartpole/random/0.csv",
            "runs/cartpole/random/1.csv",
        ]
        .map(|f| std::fs::read(dir.join(f)).ok())
    };
    let tries = 6;
    let mut held = 0;
    for _ in 0..tries {
        let out = fresh_dir("at-once");
        let spawn = || {
            Command::new(env!("CARGO_BIN_EXE_bbk-cli"))
                .args(args(&out))
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
                .expect("starts")
        };
        let (a, b) = (spawn(), spawn());
        let outcomes = [a, b].map(|c| c.wait_with_output().expect("output"));
        let fine = outcomes.iter().all(|o| {
            o.status.success()
                || (o.status.code() == Some(2) && stderr(o).contains("is writing there"))
        }) && outcomes.iter().any(|o| o.status.success());
        if fine && files(&out) == files(&reference) {
            held += 1;
        } else {
            for o in &outcomes {
                eprintln!("exit {:?}: {}", o.status.code(), stderr(o));
            }
        }
    }
    common::report_fault_cases(
        "two experiments started at once on one directory",
        held,
        tries,
    );
    assert_eq!(held, tries);
}

/// A refused directory is left exactly as it was found: no lock file, and a user's file that only
/// looks like a temporary one (`.notes.tmp-42`) is neither removed nor mistaken for bbk's.
#[test]
fn a_refused_directory_is_left_as_it_was() {
    for command in ["run", "experiment"] {
        let out = fresh_dir("left-as-it-was");
        std::fs::create_dir_all(&out).expect("created");
        std::fs::write(out.join("mine.txt"), "a user's file").expect("written");
        std::fs::write(out.join(".notes.tmp-42"), "also a user's").expect("written");
        let mut argv = vec![command, "--env", "cartpole", "--quiet", "--out", path(&out)];
        if command == "experiment" {
            argv.extend(["--methods", "random"]);
        }
        let message = refused(&bbk(&argv), command);
        assert!(message.contains("not empty"), "{command}: {message}");
        let mut left: Vec<String> = std::fs::read_dir(&out)
            .expect("listed")
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        assert_eq!(left, [".notes.tmp-42", "mine.txt"], "{command}");
    }
}

/// The growth of [`kill_until_done`]'s delay: `1/parts` of the time `whole` the uninterrupted run
/// took on this machine, now.
///
/// A step fixed in milliseconds made the count of kills a property of the machine: on a machine twice
/// as fast the resumed run finished after 17 kills and the test failed. Scaled by the measured run,
/// the kills land at the same fractions of the work on any machine.
fn kill_step(whole: Duration, parts: u32) -> Duration {
    (whole / parts).max(Duration::from_micros(200))
}

/// What [`kill_until_done`] saw: how many kills, and after how many of them every file in the
/// directory was whole.
struct Kills {
    kills: usize,
    whole_after: usize,
}

/// Runs `bbk-cli args(resume)` again and again, killing it with SIGKILL after a growing delay
/// (`first`, then `step` more each time), until one attempt finishes. After each kill, checks that
/// every file in `out` is whole. `resume` is false only for the first attempt.
fn kill_until_done(
    out: &Path,
    args: &dyn Fn(bool) -> Vec<String>,
    first: Duration,
    step: Duration,
) -> Kills {
    let mut seen = Kills {
        kills: 0,
        whole_after: 0,
    };
    let mut delay = first;
    loop {
        let mut child = Command::new(env!("CARGO_BIN_EXE_bbk-cli"))
            .args(args(seen.kills > 0))
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("starts");
        std::thread::sleep(delay);
        match child.try_wait().expect("waits") {
            Some(status) => {
                let output = child.wait_with_output().expect("output");
                assert!(
                    status.success(),
                    "after {} kills: {}",
                    seen.kills,
                    stderr(&output)
                );
                return seen;
            }
            None => {
                child.kill().expect("SIGKILL");
                child.wait().expect("reaped");
                seen.kills += 1;
                match common::files_are_whole(out) {
                    Ok(()) => seen.whole_after += 1,
                    Err(e) => eprintln!("after kill {}: {e}", seen.kills),
                }
            }
        }
        delay += step;
        assert!(seen.kills < 400, "never finished");
    }
}

/// The fault suite's kill part: `bbk-cli experiment` and `bbk-cli run --resume` killed at least 20
/// times each at moments spread over their whole run. A case is one kill (after it every file must be
/// whole) or one finished directory (it must hold the uninterrupted run's files).
#[test]
fn twenty_kills_each_and_every_resumed_directory_is_the_uninterrupted_one() {
    // bbk-cli experiment: killed anywhere (configuration, run files, summary, figures). The arm, where
    // the default's model-based prior mean costs least per ask, so that the default's files (the
    // model's steps in the checkpoint) are killed too at the cost the model-free search had on acrobot.
    let experiment = |out: &Path| {
        let out = path(out).to_string();
        move |_resume: bool| {
            [
                "experiment",
                "--env",
                "arm",
                "--methods",
                "behavior,random",
                "--runs",
                "4",
                "--episodes",
                "10",
                "--jobs",
                "2",
                "--quiet",
                "--out",
                &out,
            ]
            .map(String::from)
            .to_vec()
        }
    };
    let whole = fresh_dir("kills-experiment-whole");
    let argv = experiment(&whole)(false);
    let started = Instant::now();
    let output = bbk(&argv.iter().map(String::as_str).collect::<Vec<_>>());
    let took = started.elapsed();
    assert!(output.status.success(), "{}", stderr(&output));
    let killed = fresh_dir("kills-experiment");
    let seen = kill_until_done(
        &killed,
        &experiment(&killed),
        Duration::from_millis(15),
        // A kill loses the runs in progress, so an attempt gets further only once its delay exceeds
        // one run's time (about a quarter of the whole with 2 jobs and 8 runs): some 25 attempts, and
        // more to finish (30-33 kills in all on a 2-core EPYC, with the other fault tests beside it).
        kill_step(took, 100),
    );
    assert!(
        seen.kills >= 20,
        "only {} kills of the experiment",
        seen.kills
    );
    let files = |dir: &Path| {
        ["summary.csv", "arm.svg", "experiment.json"]
            .iter()
            .map(|f| std::fs::read(dir.join(f)).expect("written"))
            .chain((0..4).flat_map(|run| {
                ["behavior", "random"].map(|m| {
                    std::fs::read(dir.join(format!("runs/arm/{m}/{run}.csv"))).expect("run")
                })
            }))
            .collect::<Vec<_>>()
    };
    let same = files(&killed) == files(&whole);
    let experiment_held = seen.whole_after + usize::from(same);
    common::report_fault_cases("kill bbk-cli experiment", experiment_held, seen.kills + 1);

    // bbk-cli run, then --resume, killed anywhere.
    let run = |out: &Path| {
        let out = path(out).to_string();
        move |_: bool| {
            // Resume once a configuration was written (a kill may come before that).
            let resume = Path::new(&out).join("config.json").exists();
            let mut a = [
                "run",
                "--env",
                "arm",
                "--kernel",
                "behavior",
                "--episodes",
                "20",
                "--seed",
                "8",
                "--direct-budget",
                "200",
                "--quiet",
                "--out",
                &out,
            ]
            .map(String::from)
            .to_vec();
            if resume {
                a.push("--resume".into());
            }
            a
        }
    };
    let whole = fresh_dir("kills-run-whole");
    let argv = run(&whole)(false);
    let started = Instant::now();
    assert!(
        bbk(&argv.iter().map(String::as_str).collect::<Vec<_>>())
            .status
            .success()
    );
    let took = started.elapsed();
    let killed = fresh_dir("kills-run");
    let run_seen = kill_until_done(
        &killed,
        &run(&killed),
        Duration::from_millis(10),
        // A kill loses at most the episode in progress and each attempt keeps the episodes before,
        // so the delays' sum must stay well below the whole: the first 20 attempts sum to 190 steps
        // (a third of the whole) beyond their first delays; it finishes near attempt 35.
        kill_step(took, 600),
    );
    assert!(
        run_seen.kills >= 20,
        "only {} kills of the run",
        run_seen.kills
    );
    let files = |dir: &Path| {
        let mut summary: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.join("summary.json")).expect("summary"))
                .expect("json");
        summary.as_object_mut().and_then(|o| o.remove("seconds"));
        (
            std::fs::read(dir.join("episodes.csv")).expect("episodes"),
            std::fs::read(dir.join("config.json")).expect("config"),
            summary,
        )
    };
    let run_same = files(&killed) == files(&whole);
    let run_held = run_seen.whole_after + usize::from(run_same);
    common::report_fault_cases("kill bbk-cli run --resume", run_held, run_seen.kills + 1);
    assert!(
        same,
        "the killed experiment's files differ from the uninterrupted one's"
    );
    assert!(
        run_same,
        "the killed run's files differ from the uninterrupted one's"
    );
    assert_eq!(
        experiment_held,
        seen.kills + 1,
        "a kill left a file that is not whole"
    );
    assert_eq!(
        run_held,
        run_seen.kills + 1,
        "a kill left a file that is not whole"
    );
}

#[test]
fn force_starts_over_even_with_the_same_configuration() {
    let out = fresh_dir("force");
    let args = [
        "experiment",
        "--env",
        "cartpole",
        "--methods",
        "random",
        "--runs",
        "1",
        "--episodes",
        "3",
        "--quiet",
        "--out",
        path(&out),
    ];
    assert!(bbk(&args).status.success());
    let run = out.join("runs/cartpole/random/0.csv");
    let original = std::fs::read(&run).expect("run file");
    // A run file of the right shape but foreign content: a rerun keeps it (it cannot tell) ...
    let foreign =
        "episode,return,length,terminated,best_return\n1,9,9,true,9\n2,9,9,true,9\n3,9,9,true,9\n";
    std::fs::write(&run, foreign).expect("written");
    assert!(bbk(&args).status.success());
    assert_eq!(std::fs::read_to_string(&run).expect("run file"), foreign);
    // ... and --force rebuilds the directory from scratch.
    let mut forced = args.to_vec();
    forced.push("--force");
    assert!(bbk(&forced).status.success());
    assert_eq!(std::fs::read(&run).expect("run file"), original);
}
