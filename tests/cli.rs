//! The command line from outside: `tcf eval` and `tcf slice` as a user runs them.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

const TCF: &str = env!("CARGO_BIN_EXE_tcf");

fn examples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/examples")
}

fn run(args: &[&str], stdin: Option<&str>) -> Output {
    let mut child = Command::new(TCF)
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("tcf runs");
    // Feed standard input from a thread while the output is read, so neither pipe fills.
    let mut pipe = child.stdin.take().unwrap();
    let text = stdin.unwrap_or("").to_owned();
    let writer = std::thread::spawn(move || {
        // A child that stops early (bad input) closes its end: that is not an error here.
        let _ = pipe.write_all(text.as_bytes());
    });
    let output = child.wait_with_output().unwrap();
    writer.join().unwrap();
    output
}

/// `tcf eval --controls CONTROLS --points - EXTRA…` with `stdin` as the points.
fn eval_stdin(controls: &Path, extra: &[&str], stdin: &str) -> Output {
    let mut args = vec![
        "eval",
        "--controls",
        controls.to_str().unwrap(),
        "--points",
        "-",
    ];
    args.extend_from_slice(extra);
    run(&args, Some(stdin))
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

const SINE: &str = r#"{"control_points": [{"position": [0, 0, 0], "texture": "sine", "colour1": [0, 0, 0], "colour2": [1, 1, 1]}]}"#;

#[test]
fn eval_prints_full_precision_csv() {
    let dir = tempfile::tempdir().unwrap();
    let controls = write(dir.path(), "c.json", SINE);
    let points = write(dir.path(), "p.csv", "x,y,z\n0.25,0,0\n0.1,2,3\n");
    let out = run(
        &[
            "eval",
            "--controls",
            controls.to_str().unwrap(),
            "--points",
            points.to_str().unwrap(),
        ],
        None,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "x,y,z,v,r,g,b");
    assert_eq!(lines.len(), 3);
    let row: Vec<f64> = lines[2].split(',').map(|f| f.parse().unwrap()).collect();
    let v = 0.5 * (1.0 + (std::f64::consts::TAU * 0.1f64).sin());
    assert_eq!(row[..4], [0.1, 2.0, 3.0, v]);
    // Black to white in linear light: the sRGB encoding of v.
    assert!((row[4] - tcf::colour::linear_to_srgb(v)).abs() < 1e-15);
    assert!(lines[1].starts_with("0.25,0,0,1,"));
}

#[test]
fn eval_streams_standard_input_and_weights() {
    let dir = tempfile::tempdir().unwrap();
    let controls = write(
        dir.path(),
        "c.json",
        r#"{"order": 1, "control_points": [{"position": [0, 0, 0]}, {"position": [2, 0, 0]}]}"#,
    );
    let out = eval_stdin(&controls, &["--weights"], "0,0,0\n1,0,0\n");
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "x,y,z,v,r,g,b,w0,w1");
    let w: Vec<f64> = lines[1]
        .split(',')
        .skip(7)
        .map(|f| f.parse().unwrap())
        .collect();
    assert!(
        (w[0] - 5.0 / 6.0).abs() < 1e-15 && (w[1] - 1.0 / 6.0).abs() < 1e-15,
        "{w:?}"
    );
}

#[test]
fn eval_reports_bad_rows_by_line() {
    let dir = tempfile::tempdir().unwrap();
    let controls = write(dir.path(), "c.json", SINE);
    let out = eval_stdin(&controls, &[], "1,2,3\n\n4,5\n");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(
        err.contains("-: line 3: expected 3 comma-separated numbers"),
        "{err}"
    );
}

#[test]
fn bad_control_sets_exit_2_naming_file_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let controls = write(
        dir.path(),
        "bad.json",
        r#"{"control_points": [{"position": [0, 0, 0], "scale": [1, -1, 1]}]}"#,
    );
    let out = eval_stdin(&controls, &[], "0,0,0\n");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(
        err.contains(
            "bad.json: control_points[0].scale[1]: expected a finite number > 0, found -1"
        ),
        "{err}"
    );
    assert!(out.stdout.is_empty());
    let missing = dir.path().join("missing.json");
    let out = eval_stdin(&missing, &[], "");
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8(out.stderr)
            .unwrap()
            .contains("missing.json: cannot read")
    );
}

#[test]
fn usage_errors_exit_2_and_help_explains() {
    let out = run(&["eval"], None);
    assert_eq!(out.status.code(), Some(2));
    let out = run(&["--help"], None);
    assert!(out.status.success());
    let help = String::from_utf8(out.stdout).unwrap();
    assert!(help.contains("eval") && help.contains("slice"));
    let out = run(&["eval", "--help"], None);
    assert!(
        String::from_utf8(out.stdout)
            .unwrap()
            .contains("full precision")
    );
}

#[test]
fn slice_writes_a_png_whole() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("fig6.png");
    let controls = examples().join("fig6-sine.json");
    let out = run(
        &[
            "slice",
            "--controls",
            controls.to_str().unwrap(),
            "--at",
            "2",
            "--size",
            "64",
            "-o",
            png.to_str().unwrap(),
        ],
        None,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let img = image::open(&png).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (64, 64));
    // A sine pattern spans dark and light.
    let lum: Vec<u8> = img.pixels().map(|p| p[0]).collect();
    assert!(lum.iter().any(|&l| l < 30) && lum.iter().any(|&l| l > 225));
    // Only the PNG is left in the folder: no temporary file.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    let out = run(
        &[
            "slice",
            "--controls",
            controls.to_str().unwrap(),
            "--extent",
            "3,1",
            "-o",
            png.to_str().unwrap(),
        ],
        None,
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8(out.stderr).unwrap().contains("--extent"));
}

#[test]
fn eval_streams_many_blocks_in_order() {
    // 200 003 rows cross several 65 536-row blocks; every row comes back, in order.
    let dir = tempfile::tempdir().unwrap();
    let controls = write(dir.path(), "c.json", SINE);
    let rows: String = (0..200_003)
        .map(|i| format!("{},{},0\n", f64::from(i) * 1e-3, i % 7))
        .collect();
    let out = eval_stdin(&controls, &[], &rows);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(text.lines().count(), 200_004);
    let last = text.lines().last().unwrap();
    assert!(last.starts_with("200.002,5,0,"), "{last}");
}

#[test]
fn an_output_that_cannot_be_a_folder_is_refused_before_any_work() {
    // `-o` naming a file, or a folder under a file: exit 2 at once, naming `-o`; the
    // fit, render and verification never start, and the file is left as it was.
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "taken", "mine");
    let dataset = examples().join("drum-marble");
    let controls = dataset.join("controls.json");
    let dataset = dataset.to_str().unwrap();
    let under = file.join("out");
    for out in [&file, &under] {
        let out = out.to_str().unwrap();
        for args in [
            vec!["fit", dataset, "-o", out],
            vec!["run", dataset, "-o", out],
            vec![
                "verify",
                dataset,
                "--controls",
                controls.to_str().unwrap(),
                "-o",
                out,
            ],
        ] {
            let o = run(&args, None);
            let stderr = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(2), "{args:?}: {stderr}");
            assert!(
                stderr.contains("-o") && stderr.contains("expected an output folder"),
                "{args:?}: {stderr}"
            );
            assert!(!stderr.contains("fitting"), "{args:?}: {stderr}");
        }
    }
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "mine");
}

#[test]
fn export_writes_the_texture_on_the_mesh_as_glb_and_ply() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let dataset = examples().join("drum-marble");
    let controls = dataset.join("truth.json");
    let export = |controls: &Path, out: &Path, more: &[&str]| {
        let mut args = vec![
            "export",
            "--controls",
            controls.to_str().unwrap(),
            dataset.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(more);
        run(&args, None)
    };
    let o = export(&controls, &out, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let glb = std::fs::read(out.join("textured.glb")).unwrap();
    assert_eq!(&glb[..4], b"glTF");
    assert_eq!(
        u32::from_le_bytes(glb[8..12].try_into().unwrap()) as usize,
        glb.len()
    );
    // The PLY is the dataset's mesh, and its colours the set's at the vertices.
    let ply = out.join("textured.ply");
    let mesh = tcf::io::read_mesh(&tcf::render::scene::find_mesh(&dataset).unwrap()).unwrap();
    let back = tcf::io::read_mesh(&ply).unwrap();
    assert_eq!(back.triangles, mesh.triangles);
    assert_eq!(back.positions.len(), mesh.positions.len());
    let bytes = std::fs::read(&ply).unwrap();
    let body = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .unwrap()
        + 11;
    let rows: String = mesh
        .positions
        .iter()
        .take(50)
        .map(|p| format!("{},{},{}\n", p.x, p.y, p.z))
        .collect();
    let evaluated = eval_stdin(&controls, &[], &rows);
    assert!(evaluated.status.success());
    let printed = String::from_utf8_lossy(&evaluated.stdout).into_owned();
    let values = printed.lines().filter(|l| !l.starts_with('x'));
    for (k, line) in values.enumerate() {
        let f: Vec<f64> = line.split(',').map(|v| v.parse().unwrap()).collect();
        let stored = &bytes[body + 27 * k + 24..body + 27 * k + 27];
        for c in 0..3 {
            let expected = (f[4 + c] * 255.0).round() as i32;
            assert!(
                (i32::from(stored[c]) - expected).abs() <= 1,
                "vertex {k}: {stored:?} {line}"
            );
        }
    }
    // A baked texture: an embedded PNG and texture coordinates.
    let baked = dir.path().join("baked");
    let o = export(&controls, &baked, &["--texture-size", "512"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let glb = std::fs::read(baked.join("textured.glb")).unwrap();
    let json_length = u32::from_le_bytes(glb[12..16].try_into().unwrap()) as usize;
    let document: serde_json::Value = serde_json::from_slice(&glb[20..20 + json_length]).unwrap();
    assert_eq!(document["images"][0]["mimeType"], "image/png");
    assert_eq!(
        document["meshes"][0]["primitives"][0]["attributes"]["TEXCOORD_0"],
        2
    );
    // Sizes that cannot hold the mesh's triangles, or none: refused before anything is
    // written, the smallest that serves named.
    for (size, expected) in [
        ("0", "expected 1 to 8192 texels"),
        ("64", "at least 264 texels"),
    ] {
        let out = dir.path().join(format!("size{size}"));
        let o = export(&controls, &out, &["--texture-size", size]);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{stderr}");
        assert!(
            stderr.contains("--texture-size") && stderr.contains(expected),
            "{stderr}"
        );
        assert!(!out.exists());
    }
    // Bad input: the control set named, nothing written.
    let bad = write(
        dir.path(),
        "bad.json",
        "{\"version\": 1, \"control_points\": 3}",
    );
    let none = dir.path().join("none");
    let o = export(&bad, &none, &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("bad.json"));
    assert!(!none.exists());
}

#[test]
fn a_killed_run_s_temporary_files_are_removed_by_the_next() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    std::fs::create_dir(&out).unwrap();
    let stale = write(&out, ".tcf-AbC123.partial", "half of a summ");
    let kept = write(&out, "notes.txt", "the user's");
    let dataset = examples().join("drum-marble");
    let o = run(
        &[
            "verify",
            dataset.to_str().unwrap(),
            "--controls",
            dataset.join("controls.json").to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ],
        None,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!stale.exists());
    assert!(kept.exists());
    let left: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".partial"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn a_bad_photograph_is_named_before_any_stage_runs() {
    // The bundled drum with its first photograph cut to half its bytes: refused at once
    // by fit, verify and run (exit 2, the photograph named), before a stage or a render
    // is started, and nothing written.
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("drum");
    let bundled = examples().join("drum-marble");
    std::fs::create_dir_all(data.join("images")).unwrap();
    std::fs::create_dir_all(data.join("annotations")).unwrap();
    for entry in walk(&bundled) {
        let to = data.join(entry.strip_prefix(&bundled).unwrap());
        std::fs::copy(&entry, &to).unwrap();
    }
    let photo = data.join("images/drum_01.jpg");
    let bytes = std::fs::read(&photo).unwrap();
    std::fs::write(&photo, &bytes[..bytes.len() / 2]).unwrap();
    let controls = data.join("controls.json");
    let out = dir.path().join("out");
    let (data, controls, out) = (
        data.to_str().unwrap(),
        controls.to_str().unwrap(),
        out.to_str().unwrap(),
    );
    for args in [
        vec!["fit", data, "-o", out],
        vec!["run", data, "-o", out],
        vec!["verify", data, "--controls", controls, "-o", out],
    ] {
        let o = run(&args, None);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(
            stderr.contains("drum_01.jpg") && stderr.contains("decodes whole"),
            "{stderr}"
        );
        assert!(
            !stderr.contains("fitting") && !stderr.contains("render"),
            "{stderr}"
        );
        assert!(!Path::new(out).exists(), "{args:?}");
    }
}

/// Every file under `dir`, recursively.
fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            files.extend(walk(&path));
        } else {
            files.push(path);
        }
    }
    files
}
