//! The bad-input corpus (tests/corpus/cases.txt): every broken file, put into a small
//! valid dataset in place of the file it breaks, makes `tcf fit`, `verify` and `run` (and
//! `render` and `simulate`, which read a dataset as a scene, where it breaks a scene's
//! file) exit with status 2 and print one message naming the file, the place in it and
//! what was expected, with no panic and no output written.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common::{SINE, simulate, sphere_scene};

const TCF: &str = env!("CARGO_BIN_EXE_tcf");

/// One line of cases.txt.
struct Case {
    corpus: PathBuf,
    target: String,
    fragments: Vec<String>,
}

fn corpus() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/corpus")
}

fn cases() -> Vec<Case> {
    let text = std::fs::read_to_string(corpus().join("cases.txt")).unwrap();
    text.lines()
        .filter(|l| !l.trim().is_empty() && !l.starts_with('#'))
        .map(|l| {
            let mut parts = l.split('|').map(str::trim);
            let (file, target) = parts.next().unwrap().split_once("->").unwrap();
            Case {
                corpus: corpus().join(file.trim()),
                target: target.trim().to_string(),
                fragments: parts.map(String::from).collect(),
            }
        })
        .collect()
}

/// Copies the folder `from` to `to`.
fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let path = entry.path();
        if path.is_dir() {
            copy_dir(&path, &to.join(entry.file_name()));
        } else {
            std::fs::copy(&path, to.join(entry.file_name())).unwrap();
        }
    }
}

/// The flag that keeps `command` from printing progress, if it has one.
fn quiet(command: &str) -> &'static [&'static str] {
    match command {
        "fit" | "verify" | "run" => &["--quiet"],
        _ => &[],
    }
}

#[test]
fn every_broken_file_exits_2_with_one_message_naming_its_place() {
    let dir = tempfile::tempdir().unwrap();
    sphere_scene(dir.path(), SINE, r#"{"annotations": {"max_strokes": 4}}"#);
    let good = dir.path().join("good");
    simulate(dir.path(), &good);
    let cases = cases();
    assert!(cases.len() >= 50, "{} cases", cases.len());
    let mut failures = Vec::new();
    for (k, case) in cases.iter().enumerate() {
        let data = dir.path().join(format!("case{k}"));
        copy_dir(&good, &data);
        if case.target == "mesh.ply" {
            std::fs::remove_file(data.join("mesh.obj")).unwrap();
        }
        std::fs::copy(&case.corpus, data.join(&case.target)).unwrap();
        let named = Path::new(&case.target)
            .file_name()
            .unwrap()
            .to_string_lossy()
            .into_owned();
        // The fit, the verification of the dataset's own start and the two together read
        // every input; a dataset is also a scene (mesh, cameras, controls.json as the
        // truth, project.json), which render and simulate read but for its photographs
        // and annotations (a photograph images.txt names and that is missing included).
        let controls = data.join("controls.json");
        let verify_args = vec!["--controls".as_ref(), controls.as_os_str()];
        let mut commands = vec![("fit", vec![]), ("verify", verify_args), ("run", vec![])];
        let dataset_only = case.target.starts_with("images/")
            || case.target.starts_with("annotations/")
            || case.fragments.iter().any(|f| f.starts_with("images/"));
        if !dataset_only {
            commands.extend([("render", vec![]), ("simulate", vec![])]);
        }
        for (command, extra) in commands {
            let out = dir.path().join(format!("out{k}-{command}"));
            let o = Command::new(TCF)
                .arg(command)
                .arg(&data)
                .args(&extra)
                .arg("-o")
                .arg(&out)
                .args(quiet(command))
                .output()
                .unwrap();
            let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
            let mut wrong = Vec::new();
            if o.status.code() != Some(2) {
                wrong.push(format!("exit status {:?}", o.status.code()));
            }
            if stderr.lines().count() != 1 || !stderr.starts_with("tcf: ") {
                wrong.push("not one message".into());
            }
            if stderr.contains("panicked") {
                wrong.push("a panic".into());
            }
            if !stderr.contains(&named) {
                wrong.push(format!("no {named}"));
            }
            for f in &case.fragments {
                if !stderr.contains(f.as_str()) {
                    wrong.push(format!("no {f:?}"));
                }
            }
            if out.exists() {
                wrong.push("output written".into());
            }
            if !wrong.is_empty() {
                failures.push(format!(
                    "tcf {command}, {}: {}\n    {}",
                    case.corpus.display(),
                    wrong.join(", "),
                    stderr.trim()
                ));
            }
        }
    }
    assert!(failures.is_empty(), "\n{}", failures.join("\n"));
}
