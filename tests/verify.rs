//! `tcf verify` and `tcf run`: the truth verifies best, a wrong set measurably worse; the
//! metrics carry what the report shows; the report embeds everything it shows.

use std::path::Path;
use std::process::{Command, Output};

use base64::Engine;

use crate::common::{SINE, simulate, sphere_scene, sphere_scene_with_facets};

const TCF: &str = env!("CARGO_BIN_EXE_tcf");

/// Noise-free photographs and strokes: no jitter, no wrong strokes, no sensor noise.
const NOISE_FREE: &str = r#"{"photos": {"noise_sigma": 0},
  "annotations": {"jitter_px": 0, "outlier_fraction": 0, "max_strokes": 30}}"#;

fn tcf(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(TCF).args(args).output().unwrap()
}

/// Verifies `controls` on `data` into `out`, expecting success.
fn verify(data: &Path, controls: &Path, out: &Path) -> serde_json::Value {
    let o = tcf(&[
        "verify".as_ref(),
        data.as_os_str(),
        "--controls".as_ref(),
        controls.as_os_str(),
        "-o".as_ref(),
        out.as_os_str(),
        "--quiet".as_ref(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap()
}

fn number(v: &serde_json::Value) -> f64 {
    v.as_f64()
        .unwrap_or_else(|| panic!("expected a number, found {v}"))
}

/// A noise-free sphere dataset in `dir`/data.
fn noise_free_dataset(dir: &Path) -> std::path::PathBuf {
    sphere_scene_with_facets(dir, SINE, NOISE_FREE, 384);
    let data = dir.join("data");
    simulate(dir, &data);
    data
}

#[test]
fn the_truth_verifies_best_and_a_set_turned_45_degrees_badly() {
    let dir = tempfile::tempdir().unwrap();
    let data = noise_free_dataset(dir.path());
    let truth = verify(&data, &data.join("truth.json"), &dir.path().join("truth"));
    let o = &truth["overall"];
    // The photographs are the truth's renders: nothing differs.
    assert_eq!(number(&o["colour"]["delta_e_mean"]), 0.0, "{o}");
    assert_eq!(number(&o["colour"]["psnr_db"]), 150.0);
    assert!((number(&o["colour"]["ssim"]) - 1.0).abs() < 1e-9);
    assert!(number(&o["colour"]["pixels"]) > 10_000.0);
    // Stroke vertices traced on the crests lie on the truth's veins to rounding; the
    // direction samples between them lie on the spline through them, and the model's
    // direction uses the interpolated normal where the render's crests follow the flat
    // facets (here 0.94° apart): zero to a few hundredths of a degree.
    assert!(number(&o["level_px"]["p95"]) < 1e-9, "{o}");
    assert!(number(&o["directions"]["samples"]) > 200.0, "{o}");
    assert!(number(&o["directions"]["median_deg"]) < 0.1, "{o}");
    assert!(number(&o["directions"]["p95_deg"]) < 2.0, "{o}");
    assert_eq!(o["unexplained_strokes"], 0);
    let t = &truth["against_truth"];
    assert_eq!(number(&t["median_axis_deg"]), 0.0);
    assert_eq!(number(&t["median_abs_scale_error"]), 0.0);

    // Every rotation 45° further about z.
    let mut wrong = tcf::tcf::ControlSet::read(&data.join("truth.json")).unwrap();
    for p in &mut wrong.control_points {
        p.rotation[2] += 45.0;
    }
    let wrong_path = dir.path().join("wrong.json");
    std::fs::write(&wrong_path, wrong.to_json()).unwrap();
    let bad = verify(&data, &wrong_path, &dir.path().join("wrong"));
    let b = &bad["overall"];
    assert!(number(&b["directions"]["median_deg"]) > 20.0, "{b}");
    assert!(number(&b["colour"]["psnr_db"]) < 25.0, "{b}");
    assert!(number(&b["colour"]["delta_e_mean"]) > 5.0, "{b}");
    assert!(number(&b["colour"]["ssim"]) < 0.9, "{b}");
    assert!(number(&b["unexplained_strokes"]) >= 3.0, "{b}");
    assert!(number(&bad["against_truth"]["median_axis_deg"]) > 20.0);
    // Per photograph too.
    for (t, w) in truth["photos"]
        .as_array()
        .unwrap()
        .iter()
        .zip(bad["photos"].as_array().unwrap())
    {
        assert!(number(&t["colour"]["psnr_db"]) > number(&w["colour"]["psnr_db"]) + 20.0);
        assert!(
            number(&t["directions"]["median_deg"]) + 10.0 < number(&w["directions"]["median_deg"])
        );
    }
    // A wrong set's renders are written, one per photograph.
    let renders = std::fs::read_dir(dir.path().join("wrong/renders"))
        .unwrap()
        .count();
    assert_eq!(renders, 3);
}

/// Every number in `value`, with its JSON path.
fn numbers(value: &serde_json::Value, path: String, out: &mut Vec<(String, f64)>) {
    match value {
        serde_json::Value::Number(n) => out.push((path, n.as_f64().unwrap())),
        serde_json::Value::Array(a) => a
            .iter()
            .enumerate()
            .for_each(|(i, v)| numbers(v, format!("{path}[{i}]"), out)),
        serde_json::Value::Object(o) => o
            .iter()
            .for_each(|(k, v)| numbers(v, format!("{path}.{k}"), out)),
        _ => {}
    }
}

#[test]
fn run_writes_a_report_whose_figures_are_in_the_metrics_and_whose_data_is_embedded() {
    let dir = tempfile::tempdir().unwrap();
    sphere_scene(
        dir.path(),
        SINE,
        r#"{"annotations": {"jitter_px": 0.3, "outlier_fraction": 0.1, "max_strokes": 30}}"#,
    );
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let out = dir.path().join("run");
    let o = tcf(&[
        "run".as_ref(),
        data.as_os_str(),
        "-o".as_ref(),
        out.as_os_str(),
        "--quiet".as_ref(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for file in [
        "controls.json",
        "summary.json",
        "metrics.json",
        "report.html",
        "textured.glb",
    ] {
        assert!(out.join(file).is_file(), "{file}");
    }
    let metrics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();

    // Finite values, and the figures that must exist are not null.
    let mut all = Vec::new();
    numbers(&metrics, String::new(), &mut all);
    assert!(all.len() > 100);
    assert!(all.iter().all(|(_, v)| v.is_finite()));
    let photos = metrics["photos"].as_array().unwrap();
    assert_eq!(photos.len(), 3);
    for scope in photos.iter().chain([&metrics["overall"]]) {
        for key in ["delta_e_mean", "delta_e_p95", "psnr_db", "ssim"] {
            assert!(scope["colour"][key].is_number(), "{key}: {scope}");
        }
        for key in ["median_deg", "p95_deg"] {
            assert!(scope["directions"][key].is_number(), "{key}: {scope}");
        }
    }
    assert!(metrics["fit"]["stages"].as_array().unwrap().len() >= 2);
    assert!(metrics["against_truth"]["points"].as_array().unwrap().len() == 3);

    // What the report prints is in the metrics, with the digits it prints.
    let o = &metrics["overall"];
    let shown = [
        format!("{:.2}", number(&o["colour"]["delta_e_mean"])),
        format!("{:.2}", number(&o["colour"]["delta_e_p95"])),
        format!("{:.2}", number(&o["colour"]["psnr_db"])),
        format!("{:.4}", number(&o["colour"]["ssim"])),
        format!("{:.2}°", number(&o["directions"]["median_deg"])),
        format!(
            "{:.2}°",
            number(&metrics["against_truth"]["median_axis_deg"])
        ),
        format!("{:.2} s", number(&metrics["fit"]["seconds"])),
    ];
    for text in &shown {
        assert!(html.contains(text.as_str()), "the report lacks {text}");
    }
    for p in photos {
        let row = format!(
            "<td>{:.2}</td><td>{:.2}</td><td>{:.2}</td><td>{:.4}</td><td>{}</td>",
            number(&p["colour"]["delta_e_mean"]),
            number(&p["colour"]["delta_e_p95"]),
            number(&p["colour"]["psnr_db"]),
            number(&p["colour"]["ssim"]),
            p["colour"]["pixels"]
        );
        assert!(html.contains(&row), "the report lacks {row}");
        for count in p["directions"]["histogram"]["counts"].as_array().unwrap() {
            if number(count) > 0.0 {
                assert!(html.contains(&format!(">{count}</text>")));
            }
        }
    }
    for stage in metrics["fit"]["stages"].as_array().unwrap() {
        assert!(html.contains(stage["name"].as_str().unwrap()));
    }

    // Only embedded data: every src and href is a data URL or a link within the page, and
    // every embedded image decodes to the size the page draws.
    let mut images = 0;
    for attribute in ["src=\"", "href=\""] {
        for (at, _) in html.match_indices(attribute) {
            let value = &html[at + attribute.len()..];
            let value = &value[..value.find('"').unwrap()];
            if let Some(rest) = value.strip_prefix("data:image/jpeg;base64,") {
                let bytes = base64::engine::general_purpose::STANDARD
                    .decode(rest)
                    .unwrap();
                let image = image::load_from_memory(&bytes).unwrap();
                assert_eq!((image.width(), image.height()), (320, 240));
                images += 1;
            } else {
                assert!(
                    value.starts_with('#'),
                    "a reference out of the page: {value}"
                );
            }
        }
    }
    assert_eq!(
        images,
        3 * 3,
        "photograph, render and difference per photograph"
    );
    let without_namespace = html.replace("xmlns=\"http://www.w3.org/2000/svg\"", "");
    assert!(!without_namespace.contains("http://") && !without_namespace.contains("https://"));
    let mut text = html.clone();
    while let Some(at) = text.find("data:image/jpeg;base64,") {
        let end = at + text[at..].find('"').unwrap();
        text.replace_range(at..end, "");
    }
    assert!(!text.contains("<script") && !text.contains("NaN") && !text.contains("inf"));
}

#[test]
fn verify_reads_the_fit_summary_beside_the_set_and_rejects_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let data = noise_free_dataset(dir.path());
    // A summary beside the set is read for the cost plot; a broken one is an input error.
    let fitted = dir.path().join("fitted");
    std::fs::create_dir(&fitted).unwrap();
    std::fs::copy(data.join("truth.json"), fitted.join("controls.json")).unwrap();
    std::fs::write(fitted.join("summary.json"), "{\"converged\": 3}").unwrap();
    let out = dir.path().join("out");
    let args = |controls: &Path| {
        vec![
            "verify".into(),
            data.clone().into_os_string(),
            "--controls".into(),
            controls.as_os_str().to_owned(),
            "-o".into(),
            out.clone().into_os_string(),
            "--quiet".into(),
        ]
    };
    let run = |a: Vec<std::ffi::OsString>| Command::new(TCF).args(a).output().unwrap();
    let o = run(args(&fitted.join("controls.json")));
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("summary.json") && e.contains("converged"), "{e}");
    assert!(!out.join("report.html").exists() && !out.join("metrics.json").exists());

    // A set that is not a control set names its file and field.
    let broken = dir.path().join("broken.json");
    std::fs::write(
        &broken,
        r#"{"control_points": [{"position": [0, 0], "texture": "sine"}]}"#,
    )
    .unwrap();
    let o = run(args(&broken));
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("broken.json") && e.contains("position"), "{e}");

    // A set of another size than the truth verifies, without a truth comparison.
    let mut one = tcf::tcf::ControlSet::read(&data.join("truth.json")).unwrap();
    one.control_points.truncate(1);
    let one_path = dir.path().join("one.json");
    std::fs::write(&one_path, one.to_json()).unwrap();
    let m = verify(&data, &one_path, &out);
    assert!(m["against_truth"].is_null() && m["fit"].is_null());

    // The dataset is never an output: its controls.json is an input.
    let before = std::fs::read(data.join("controls.json")).unwrap();
    for command in ["run", "fit"] {
        let o = Command::new(TCF)
            .args([
                command.as_ref(),
                data.as_os_str(),
                "-o".as_ref(),
                data.as_os_str(),
            ])
            .output()
            .unwrap();
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{e}");
        assert!(e.contains("-o") && e.contains("input folder"), "{e}");
    }
    assert_eq!(std::fs::read(data.join("controls.json")).unwrap(), before);
}

/// `value` without the wall times, which no two runs share.
fn without_times(value: &mut serde_json::Value) {
    match value {
        serde_json::Value::Object(o) => {
            o.retain(|k, _| !k.ends_with("seconds"));
            o.values_mut().for_each(without_times);
        }
        serde_json::Value::Array(a) => a.iter_mut().for_each(without_times),
        _ => {}
    }
}

#[test]
fn a_run_gives_the_same_bytes_on_one_thread_and_on_two() {
    let dir = tempfile::tempdir().unwrap();
    sphere_scene(
        dir.path(),
        SINE,
        r#"{"annotations": {"jitter_px": 0.3, "outlier_fraction": 0.1, "max_strokes": 20}}"#,
    );
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let run = |threads: &str| {
        let out = dir.path().join(format!("run{threads}"));
        let o = Command::new(TCF)
            .args([
                "run".as_ref(),
                data.as_os_str(),
                "-o".as_ref(),
                out.as_os_str(),
            ])
            .arg("--quiet")
            .env("RAYON_NUM_THREADS", threads)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        out
    };
    let (one, two) = (run("1"), run("2"));
    let read = |p: std::path::PathBuf| std::fs::read(p).unwrap();
    assert!(read(one.join("controls.json")) == read(two.join("controls.json")));
    for entry in std::fs::read_dir(one.join("renders")).unwrap() {
        let name = entry.unwrap().file_name();
        assert!(read(one.join("renders").join(&name)) == read(two.join("renders").join(&name)));
    }
    let metrics = |p: &Path| {
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(p.join("metrics.json")).unwrap())
                .unwrap();
        without_times(&mut v);
        v.as_object_mut().unwrap().remove("controls");
        v
    };
    assert_eq!(metrics(&one), metrics(&two));
}
