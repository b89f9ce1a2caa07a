//! The fit's verdict (`summary.json` → `verdict`): a fit that explains its data says so; a
//! converged fit of strokes drawn on other photographs than their own does not, names
//! them, and exits 1 with `--strict`.

use std::path::Path;
use std::process::{Command, Output};

use crate::common::{SINE, simulate, sphere_scene};

const TCF: &str = env!("CARGO_BIN_EXE_tcf");

fn fit(data: &Path, out: &Path, strict: bool) -> (Output, serde_json::Value) {
    let mut command = Command::new(TCF);
    command.arg("fit").arg(data).arg("-o").arg(out);
    if strict {
        command.arg("--strict");
    }
    let o = command.output().unwrap();
    let summary = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&o.stderr)));
    (o, summary)
}

/// Every photograph's strokes moved onto the next of the sphere scene's three.
fn strokes_onto_the_next_photograph(data: &Path) {
    let annotations = data.join("annotations");
    let read = |i: usize| std::fs::read(annotations.join(format!("view{i}.json"))).unwrap();
    let files = [read(0), read(1), read(2)];
    for (i, file) in files.iter().enumerate() {
        std::fs::write(annotations.join(format!("view{}.json", (i + 1) % 3)), file).unwrap();
    }
}

#[test]
fn a_fit_says_whether_it_explains_its_data() {
    let dir = tempfile::tempdir().unwrap();
    sphere_scene(
        dir.path(),
        SINE,
        r#"{"annotations": {"jitter_px": 0.3, "max_strokes": 30}}"#,
    );
    let data = dir.path().join("data");
    simulate(dir.path(), &data);

    // The strokes where they were drawn: explained, exit 0 even with --strict.
    let (o, summary) = fit(&data, &dir.path().join("right"), true);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{stderr}");
    let verdict = &summary["verdict"];
    assert_eq!(verdict["explained"], true, "{verdict}");
    assert!(verdict["reasons"].as_array().unwrap().is_empty());
    assert!(verdict["strokes"].as_u64().unwrap() >= 8, "{verdict}");
    assert!(
        verdict["colour"]["variance_explained"].as_f64().unwrap() > 0.9,
        "{verdict}"
    );
    assert!(stderr.contains("the fit explains its data"), "{stderr}");

    // Every photograph's strokes moved onto the next photograph: no set explains them.
    strokes_onto_the_next_photograph(&data);
    let (o, summary) = fit(&data, &dir.path().join("wrong"), false);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{stderr}");
    let verdict = &summary["verdict"];
    assert_eq!(verdict["explained"], false, "{verdict}");
    // With ten strokes a wrong geometry can follow most of them; its texture then does not
    // lie on the photographs' veins.
    assert!(
        verdict["colour"]["variance_explained"].as_f64().unwrap() < 0.5,
        "{verdict}"
    );
    assert!(!verdict["reasons"].as_array().unwrap().is_empty());
    assert!(
        !verdict["photos"].as_array().unwrap().is_empty(),
        "{verdict}"
    );
    assert!(stderr.contains("DOES NOT EXPLAIN"), "{stderr}");
    let controls = tcf::tcf::ControlSet::read(&dir.path().join("wrong/controls.json")).unwrap();
    assert_eq!(controls.fit.as_ref().unwrap()["explained"], false);

    // The report says so in red, beside the photographs that disagree.
    let report = dir.path().join("report");
    let o = Command::new(TCF)
        .arg("verify")
        .arg(&data)
        .arg("--controls")
        .arg(dir.path().join("wrong/controls.json"))
        .args(["--quiet", "-o"])
        .arg(&report)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let page = std::fs::read_to_string(report.join("report.html")).unwrap();
    assert!(page.contains(r#"<div class="verdict bad"><b>The fit does not explain its data.</b>"#));
    assert!(page.contains("its strokes disagree with the fit"));

    // --strict: written all the same, and exit 1, whether or not the solver converged.
    let (o, _) = fit(&data, &dir.path().join("strict"), true);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("does not explain its data"), "{stderr}");
    assert!(dir.path().join("strict/controls.json").is_file());
}

#[test]
fn a_fit_of_the_rotations_alone_is_judged_on_the_pixels_too() {
    // The palette is not fitted, so no colour stage runs; the pixel stage compared the
    // photographs all the same, and the verdict asks them, drawn with the set's colours.
    let dir = tempfile::tempdir().unwrap();
    sphere_scene(
        dir.path(),
        SINE,
        r#"{"fit": ["rotation"], "annotations": {"jitter_px": 0.3, "max_strokes": 30}}"#,
    );
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let (o, summary) = fit(&data, &dir.path().join("right"), false);
    let verdict = &summary["verdict"];
    assert_eq!(verdict["explained"], true, "{verdict}");
    let right = verdict["colour"]["variance_explained"].as_f64();
    assert!(right.is_some_and(|v| v > 0.9), "{verdict}");
    assert!(o.status.success());

    // The strokes moved onto the next photograph: the veins miss the photographs'.
    strokes_onto_the_next_photograph(&data);
    let (_, summary) = fit(&data, &dir.path().join("wrong"), false);
    let verdict = &summary["verdict"];
    assert_eq!(verdict["explained"], false, "{verdict}");
    let wrong = verdict["colour"]["variance_explained"].as_f64();
    assert!(wrong.is_some_and(|v| v < 0.5), "{verdict}");
}
