//! `tcf eval` against an independent implementation of SPEC (tests/reference/, Python,
//! decimal-arithmetic weights) on random and hard cases: every column agrees to 1e-9.

use std::path::Path;
use std::process::Command;

const TCF: &str = env!("CARGO_BIN_EXE_tcf");

/// A small deterministic generator (xorshift64*), so the cases are the same every run.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

fn python() -> Option<&'static str> {
    ["python3", "python"].into_iter().find(|p| {
        Command::new(p)
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
    })
}

fn random_set(rng: &mut Rng, textures: &[&str], n: usize, order: f64) -> String {
    let mut points = Vec::new();
    for i in 0..n {
        let mut c = || {
            format!(
                "[{}, {}, {}]",
                rng.range(-4.0, 4.0),
                rng.range(-4.0, 4.0),
                rng.range(-1.0, 3.0)
            )
        };
        let position = c();
        let offset = c();
        let colour1 = format!("[{}, {}, {}]", rng.next(), rng.next(), rng.next());
        let colour2 = format!("[{}, {}, {}]", rng.next(), rng.next(), rng.next());
        let scale = format!(
            "[{}, {}, {}]",
            rng.range(0.3, 3.0),
            rng.range(0.3, 3.0),
            rng.range(0.3, 3.0)
        );
        let rotation = format!(
            "[{}, {}, {}]",
            rng.range(-720.0, 720.0),
            rng.range(-90.0, 90.0),
            rng.range(-3600.0, 3600.0)
        );
        points.push(format!(
            r#"{{"position": {position}, "texture": "{}", "colour1": {colour1}, "colour2": {colour2},
               "turbulence": {}, "scale": {scale}, "rotation": {rotation}, "offset": {offset}}}"#,
            textures[i % textures.len()],
            rng.range(0.0, 0.8),
        ));
    }
    format!(
        r#"{{"version": 1, "order": {order}, "radius": {}, "control_points": [{}]}}"#,
        rng.range(0.5, 2.0),
        points.join(",")
    )
}

fn parse_csv(text: &str) -> Vec<Vec<f64>> {
    text.lines()
        .skip(1)
        .map(|l| l.split(',').map(|f| f.parse().unwrap()).collect())
        .collect()
}

fn compare(dir: &Path, python: &str, name: &str, controls: &str, points: &str) {
    let c = dir.join(format!("{name}.json"));
    let p = dir.join(format!("{name}.csv"));
    std::fs::write(&c, controls).unwrap();
    std::fs::write(&p, points).unwrap();
    let ours = Command::new(TCF)
        .args(["eval", "--controls"])
        .arg(&c)
        .arg("--points")
        .arg(&p)
        .output()
        .unwrap();
    assert!(
        ours.status.success(),
        "{name}: {}",
        String::from_utf8_lossy(&ours.stderr)
    );
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/reference/tcf_reference.py");
    let theirs = Command::new(python)
        .arg(script)
        .arg(&c)
        .arg(&p)
        .output()
        .unwrap();
    assert!(
        theirs.status.success(),
        "{name}: {}",
        String::from_utf8_lossy(&theirs.stderr)
    );
    let (a, b) = (
        parse_csv(&String::from_utf8(ours.stdout).unwrap()),
        parse_csv(&String::from_utf8(theirs.stdout).unwrap()),
    );
    assert_eq!(a.len(), b.len(), "{name}: row counts");
    for (row, (x, y)) in a.iter().zip(&b).enumerate() {
        for (col, (u, v)) in x.iter().zip(y).enumerate() {
            assert!(
                (u - v).abs() <= 1e-9,
                "{name}, row {row}, column {col}: tcf {u}, reference {v}"
            );
        }
    }
}

#[test]
fn eval_agrees_with_an_independent_implementation() {
    let Some(python) = python() else {
        eprintln!("skipped: no python3 for the reference implementation");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let textures: [&[&str]; 5] = [
        &["sine"],
        &["marble"],
        &["wood"],
        &["checker"],
        &["sine", "marble", "wood"],
    ];
    for (case, tex) in textures.iter().enumerate() {
        for order in [1.0, 2.0, 3.7] {
            let controls = random_set(&mut rng, tex, 1 + case % 4 + 2, order);
            let points: String = (0..40)
                .map(|_| {
                    format!(
                        "{},{},{}\n",
                        rng.range(-6.0, 6.0),
                        rng.range(-6.0, 6.0),
                        rng.range(-2.0, 4.0)
                    )
                })
                .collect();
            compare(
                dir.path(),
                python,
                &format!("random-{case}-{order}"),
                &controls,
                &points,
            );
        }
    }
    // Hard cases: a point on a control point; coincident control points; windings of
    // 3600°; orders 100 and 0.1.
    let hard = r##"{"order": 100, "control_points": [
        {"position": [0, 0, 0], "texture": "sine", "rotation": [0, 0, 0]},
        {"position": [0, 0, 0], "texture": "sine", "rotation": [0, 0, 3600], "colour1": "#804020"},
        {"position": [1, 0, 0], "texture": "sine", "rotation": [0, 0, 45], "scale": [2, 2, 2]}]}"##;
    let points = "0,0,0\n1,0,0\n0.5,0.1,0\n0.3,0.2,0.1\n0.9,-0.4,0.2\n";
    compare(dir.path(), python, "hard-100", hard, points);
    compare(
        dir.path(),
        python,
        "hard-0.1",
        &hard.replace("\"order\": 100", "\"order\": 0.1"),
        points,
    );
    // Distances up to 1e12 at k = 100, where d^(2k) = 1e2400. The pattern is left
    // unrotated (a rotated sine of a coordinate near 1e12 is ill-conditioned in any
    // implementation); the colours carry the weights.
    let far = r##"{"order": 100, "control_points": [
        {"position": [0, 0, 0], "texture": "sine", "colour1": "#ff0000", "colour2": "#00ff00"},
        {"position": [1, 0, 0], "texture": "sine", "colour1": "#0000ff", "colour2": "#ffff00"},
        {"position": [0, 1, 1], "texture": "sine", "colour1": "#808080", "colour2": "#00ffff"}]}"##;
    let points = "1e12,0,0\n-1e12,1e12,1e12\n0,0,1e12\n0.1,1e11,-1e12\n";
    compare(dir.path(), python, "far-100", far, points);
    compare(
        dir.path(),
        python,
        "far-2",
        &far.replace("\"order\": 100", "\"order\": 2"),
        points,
    );
}
