//! `tcf fit`: round trips through `tcf simulate`, and the estimator's Jacobian against
//! central differences.

use std::path::Path;
use std::process::Command;

use crate::common::{SINE, TURNED, simulate, sphere_scene};
use tcf::dataset::Dataset;
use tcf::fit::observations::{Observations, SamplingSettings};
use tcf::fit::problem::{GeometricProblem, Layout, ResidualSettings};
use tcf::fit::weights::Weighting;
use tcf::project::{FitField, Levels, Loss};

const TCF: &str = env!("CARGO_BIN_EXE_tcf");

/// The truth of a simulated dataset and its stroke samples with the truth's exact weights.
fn truth_and_samples(data: &Path) -> (tcf::tcf::ControlSet, Observations) {
    let dataset = Dataset::load(data).unwrap();
    let truth = dataset.truth.clone().unwrap();
    let positions: Vec<glam::DVec3> = truth
        .control_points
        .iter()
        .map(|p| glam::DVec3::from_array(p.position))
        .collect();
    let weighting = Weighting::new(&positions, truth.order, truth.radius, 0);
    let settings = SamplingSettings {
        spacing_px: 4.0,
        level_stride: 1,
        max_view_angle_deg: 75.0,
    };
    let obs = Observations::new(&dataset, &weighting, &settings);
    (truth, obs)
}

/// The `SINE` sphere simulated with 0.3 px of jitter: its truth and stroke samples.
fn sine_sphere_samples() -> (tcf::tcf::ControlSet, Observations) {
    let dir = tempfile::tempdir().unwrap();
    sphere_scene(dir.path(), SINE, r#"{"annotations": {"jitter_px": 0.3}}"#);
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    truth_and_samples(&data)
}

/// The cost of `problem` at `x`.
fn cost(problem: &GeometricProblem, x: &nalgebra::DVector<f64>) -> f64 {
    tcf::fit::lm::NormalEquations::cost(problem, x).unwrap()
}

/// The sine problem of `layout` on `obs` from `base`, plain least squares.
fn sine_problem<'a>(
    obs: &'a Observations,
    layout: Layout,
    base: tcf::tcf::ControlSet,
    directions: bool,
    levels: Option<Levels>,
) -> GeometricProblem<'a> {
    let start = layout.pack(&base);
    let points = base.control_points.len();
    GeometricProblem {
        observations: obs,
        layout,
        base,
        textures: tcf::fit::problem::Textures::single(tcf::texture::TextureKind::Sine, points),
        params: tcf::texture::PatternParams::default(),
        turbulence_on: false,
        settings: ResidualSettings {
            directions,
            levels,
            crest: 0.25,
            loss: Loss::Linear,
            direction_scale: 0.2,
            level_scale_px: 1.5,
            prior_weight: 0.0,
            smoothness_weight: 0.0,
            exact_phase_gradient: true,
        },
        start,
        rotation_prior: Vec::new(),
        neighbours: Vec::new(),
        photometric: None,
        nearest: 0,
        ties: Vec::new(),
        far_field: None,
        normal_plan: Default::default(),
        block_pool: Default::default(),
    }
}

/// The rotation prior adds `½ w_j (θ − θ₀)²` for every rotation angle of point j and
/// nothing for the other fields, on top of the prior on every parameter, and its rows are
/// the cost's.
#[test]
fn the_rotation_prior_holds_the_angles_alone() {
    let (truth, obs) = sine_sphere_samples();
    let layout = Layout::new(&[FitField::Rotation, FitField::Scale], 3);
    let per_point = layout.per_point();
    let mut problem = sine_problem(&obs, layout, truth, true, Some(Levels::Free));
    let start = problem.start.clone();
    // Every parameter moved: rotations by 0.1 rad and more, log-scales by 0.2 and more.
    let moved = start.map_with_location(|i, _, v| {
        let size = if i % per_point < 3 { 0.1 } else { 0.2 };
        v + size * (1.0 + (i % 3) as f64)
    });
    let plain = cost(&problem, &moved);
    // The first point's rotation alone is held.
    let rotation_shift: f64 = (0..3).map(|i| (moved[i] - start[i]).powi(2)).sum();
    let every_shift = (&moved - &start).norm_squared();
    for (prior, rotation_prior) in [(0.0, 10.0), (0.5, 10.0), (0.5, 0.0)] {
        problem.settings.prior_weight = prior;
        problem.rotation_prior = vec![rotation_prior, 0.0, 0.0];
        let expected = plain + 0.5 * (prior * every_shift + rotation_prior * rotation_shift);
        let held = cost(&problem, &moved);
        assert!(
            (held - expected).abs() <= 1e-9 * expected,
            "{prior} {rotation_prior}: {held} against {expected}"
        );
        // The normal equations' gradient is the cost's, the prior's rows included.
        let lin = tcf::fit::lm::NormalEquations::linearise(&problem, &moved).unwrap();
        let h = 1e-6;
        for k in 0..moved.len() {
            let (mut plus, mut minus) = (moved.clone(), moved.clone());
            plus[k] += h;
            minus[k] -= h;
            let fd = (cost(&problem, &plus) - cost(&problem, &minus)) / (2.0 * h);
            assert!(
                (fd - lin.gradient[k]).abs() <= 1e-5 * lin.gradient.amax(),
                "{k}: {fd} against {}",
                lin.gradient[k]
            );
        }
    }
}

#[test]
fn the_jacobian_matches_central_differences() {
    let dir = tempfile::tempdir().unwrap();
    sphere_scene(dir.path(), SINE, r#"{"annotations": {"jitter_px": 0.3}}"#);
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let (truth, obs) = truth_and_samples(&data);
    assert!(obs.directions.len() > 50, "{}", obs.directions.len());
    // Every field, with the positions fixed and moving (the weight tables rebuilt).
    let fields = [FitField::Rotation, FitField::Scale, FitField::Offset];
    let moving = [fields.as_slice(), &[FitField::Position]].concat();
    // And ∇φ with the attributes held at the point (the weights' gradient ignored).
    for (levels, fields, exact) in [
        (None, fields.as_slice(), true),
        (Some(Levels::Crest), &fields, true),
        (Some(Levels::Free), &fields, true),
        (None, &moving, true),
        (Some(Levels::Crest), &moving, true),
        (Some(Levels::Free), &moving, true),
        (None, &fields, false),
        (Some(Levels::Crest), &moving, false),
    ] {
        let layout = Layout::new(fields, 3);
        let mut base = truth.clone();
        for (j, p) in base.control_points.iter_mut().enumerate() {
            p.rotation[1] += 7.0;
            p.scale[0] *= 1.05;
            p.position[j % 3] += 0.1;
        }
        let start = layout.pack(&base);
        let mut problem = sine_problem(&obs, layout, base, levels.is_none(), levels);
        problem.settings.exact_phase_gradient = exact;
        let (r, j) = problem.jacobian(&start);
        if !exact {
            // Held attributes change the residuals: the setting is in force.
            problem.settings.exact_phase_gradient = true;
            let (exact_r, _) = problem.jacobian(&start);
            assert!((&exact_r - &r).amax() > 1e-3, "{}", (&exact_r - &r).amax());
            problem.settings.exact_phase_gradient = false;
        }
        let h = 1e-6;
        let mut worst: f64 = 0.0;
        for k in 0..start.len() {
            let mut plus = start.clone();
            plus[k] += h;
            let mut minus = start.clone();
            minus[k] -= h;
            let (rp, _) = problem.jacobian(&plus);
            let (rm, _) = problem.jacobian(&minus);
            assert_eq!(rp.len(), r.len());
            for i in 0..r.len() {
                let fd = (rp[i] - rm[i]) / (2.0 * h);
                // Relative to the column, or absolute where it is (next to) zero: with the
                // attributes held, the scale along the vein normal no longer turns ∇φ, and
                // differences of 1e-6 only see rounding there (1e-10).
                let floor = if exact { 1e-9 } else { 1e-4 };
                let col = j.column(k).amax().max(floor);
                worst = worst.max((fd - j[(i, k)]).abs() / col);
            }
        }
        assert!(worst < 1e-5, "{levels:?} {fields:?} exact {exact}: {worst}");
    }
    // The photographs' pixels as residuals of the geometry, the palette held.
    let dataset = Dataset::load(&data).unwrap();
    let pixels = tcf::fit::colours::colour_samples(&dataset, 8).unwrap();
    assert!(pixels.len() > 500, "{}", pixels.len());
    let positions: Vec<glam::DVec3> = truth
        .control_points
        .iter()
        .map(|p| glam::DVec3::from_array(p.position))
        .collect();
    let weighting = Weighting::new(&positions, truth.order, truth.radius, 0);
    let palette = |pick: fn(&tcf::tcf::ControlPoint) -> [f64; 3]| -> Vec<[f64; 3]> {
        truth
            .control_points
            .iter()
            .map(|p| tcf::colour::rgb_srgb_to_linear(pick(p)))
            .collect()
    };
    let pixel_weights = weighting.table(&pixels.iter().map(|p| p.position).collect::<Vec<_>>());
    for fields in [fields.as_slice(), &moving] {
        let layout = Layout::new(fields, 3);
        let mut base = truth.clone();
        for (j, p) in base.control_points.iter_mut().enumerate() {
            p.rotation[2] -= 3.0;
            p.scale[0] *= 0.97;
            p.position[(j + 1) % 3] -= 0.1;
        }
        let start = layout.pack(&base);
        let mut problem = sine_problem(&obs, layout, base, false, None);
        problem.photometric = Some(tcf::fit::problem::Photometric {
            samples: &pixels,
            weights: &pixel_weights,
            colour1: palette(|p| p.colour1),
            colour2: palette(|p| p.colour2),
            scale: 0.05,
            weight: 1.0,
        });
        let (r, j) = problem.jacobian(&start);
        assert_eq!(r.len(), 3 * pixels.len());
        // The normal equations are the Jacobian's, a pixel's rank-one rows included.
        let normal = tcf::fit::lm::NormalEquations::linearise(&problem, &start).unwrap();
        let (jtr, jtj) = (j.transpose() * &r, j.transpose() * &j);
        assert!((&normal.gradient - &jtr).amax() <= 1e-12 * jtr.amax());
        let tcf::fit::lm::Curvature::Dense(hessian) = &normal.hessian else {
            panic!("a dense problem")
        };
        assert!((hessian - &jtj).amax() <= 1e-12 * jtj.amax());
        let h = 1e-6;
        let mut worst: f64 = 0.0;
        for k in 0..start.len() {
            let (mut plus, mut minus) = (start.clone(), start.clone());
            plus[k] += h;
            minus[k] -= h;
            let (rp, rm) = (problem.jacobian(&plus).0, problem.jacobian(&minus).0);
            let col = j.column(k).amax().max(1e-9);
            for i in 0..r.len() {
                worst = worst.max(((rp[i] - rm[i]) / (2.0 * h) - j[(i, k)]).abs() / col);
            }
        }
        assert!(worst < 1e-5, "pixels {fields:?}: {worst}");
    }
}

#[test]
fn the_jacobian_of_a_set_of_several_texture_ids_matches_central_differences() {
    // Sine, wood and turbulent marble blended (SPEC §3.4): the phase is the ids' phases
    // averaged by their summed weights, whose gradients turn ∇φ too.
    let dir = tempfile::tempdir().unwrap();
    sphere_scene(dir.path(), SINE, r#"{"annotations": {"jitter_px": 0.3}}"#);
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let (truth, obs) = truth_and_samples(&data);
    let mut base = truth.clone();
    base.control_points[1].texture = tcf::texture::TextureKind::Wood;
    base.control_points[2].texture = tcf::texture::TextureKind::Marble;
    for p in &mut base.control_points {
        p.turbulence = 0.2;
        p.rotation[1] += 7.0;
    }
    let fields = [
        FitField::Rotation,
        FitField::Scale,
        FitField::Offset,
        FitField::Turbulence,
    ];
    let textures = tcf::fit::problem::Textures::of_set(&base);
    assert_eq!(textures.ids().len(), 3);
    // Wood shows the scale along z′, sine and marble do not, so the blend fits it.
    let layout = Layout::for_textures(&fields, 3, textures.ids());
    assert_eq!(layout.per_point(), 3 + 2 + 3 + 1);
    for levels in [None, Some(Levels::Free)] {
        let mut problem =
            sine_problem(&obs, layout.clone(), base.clone(), levels.is_none(), levels);
        problem.textures = textures.clone();
        problem.turbulence_on = true;
        let start = layout.pack(&base);
        // The model's vein directions are the TCF's, through its blended phase.
        let tcf = tcf::tcf::Tcf::new(&base, problem.params);
        let mut scratch = tcf::tcf::Scratch::default();
        let model = problem.model_directions(&start);
        let mut blended = 0;
        for (sample, m) in obs.directions.iter().zip(&model) {
            let e = tcf.evaluate_with_gradient(sample.position, &mut scratch);
            let expected = sample
                .image_vector(sample.normal.cross(e.phase_gradient))
                .normalize();
            let m = m.unwrap();
            assert!(m.perp_dot(expected).abs() < 1e-9, "{m} vs {expected}");
            blended += usize::from(scratch.weights().iter().all(|w| *w > 0.1));
        }
        assert!(blended > 20, "{blended}");
        let (r, _) = problem.jacobian(&start);
        assert!(r.iter().all(|v| v.is_finite()) && r.len() > 100);
        // Wood's rings turn some samples' vein direction nearly into the view, where the
        // residual bends too sharply for plain differences.
        let worst = richardson_worst(&problem, &start);
        assert!(worst < 1e-6, "{levels:?}: {worst}");
    }
    // The photographs' pixels too, whose values and their derivatives come in closed form
    // (no dual numbers): through the blend, the turbulent marble's noise and every field.
    let dataset = Dataset::load(&data).unwrap();
    let pixels = tcf::fit::colours::colour_samples(&dataset, 8).unwrap();
    let positions: Vec<glam::DVec3> = base
        .control_points
        .iter()
        .map(|p| glam::DVec3::from_array(p.position))
        .collect();
    let weighting = Weighting::new(&positions, base.order, base.radius, 0);
    let pixel_weights = weighting.table(&pixels.iter().map(|p| p.position).collect::<Vec<_>>());
    let mut problem = sine_problem(&obs, layout.clone(), base.clone(), true, None);
    problem.textures = textures.clone();
    problem.turbulence_on = true;
    problem.photometric = Some(tcf::fit::problem::Photometric {
        samples: &pixels,
        weights: &pixel_weights,
        colour1: vec![[0.8, 0.75, 0.7]; 3],
        colour2: vec![[0.1, 0.15, 0.3], [0.2, 0.1, 0.1], [0.05, 0.3, 0.1]],
        scale: 0.05,
        weight: 1.0,
    });
    let start = layout.pack(&base);
    let (r, _) = problem.jacobian(&start);
    assert!(r.iter().all(|v| v.is_finite()) && r.len() > 3 * pixels.len());
    let worst = richardson_worst(&problem, &start);
    assert!(worst < 1e-6, "pixels: {worst}");
}

/// The largest difference between `problem`'s Jacobian at `start` and central differences
/// at h and h/2, Richardson-extrapolated (error O(h⁴)), relative to each column's largest
/// entry (or 1e-9).
fn richardson_worst(problem: &GeometricProblem, start: &nalgebra::DVector<f64>) -> f64 {
    let (_, j) = problem.jacobian(start);
    let central = |k: usize, h: f64| {
        let (mut plus, mut minus) = (start.clone(), start.clone());
        plus[k] += h;
        minus[k] -= h;
        (problem.jacobian(&plus).0 - problem.jacobian(&minus).0) / (2.0 * h)
    };
    let mut worst: f64 = 0.0;
    for k in 0..start.len() {
        let fd = (central(k, 5e-7) * 4.0 - central(k, 1e-6)) / 3.0;
        let col = j.column(k).amax().max(1e-9);
        worst = worst.max((fd - j.column(k)).amax() / col);
    }
    worst
}

#[test]
fn the_scales_along_the_veins_of_turbulent_marble_follow_the_scale_across_them() {
    // Marble's noise is as coarse along its veins as the scales there say, so the one
    // scale parameter of a planar texture moves all three, in the start's ratio; the
    // Jacobian carries the noise's share of all three.
    let (truth, obs) = sine_sphere_samples();
    let mut base = truth.clone();
    for (j, p) in base.control_points.iter_mut().enumerate() {
        p.texture = tcf::texture::TextureKind::Marble;
        p.turbulence = 0.3;
        p.rotation[2] += 5.0;
        // Along the veins 1.5 and 0.8 times the scale across them, on the first point.
        if j == 0 {
            p.scale = [p.scale[0], 1.5 * p.scale[0], 0.8 * p.scale[0]];
        }
    }
    let fields = [FitField::Rotation, FitField::Scale];
    let textures = tcf::fit::problem::Textures::of_set(&base);
    let layout = Layout::for_textures(&fields, 3, textures.ids());
    assert_eq!(layout.per_point(), 3 + 1);
    let start = layout.pack(&base);
    // Written back: the scale across times 1.2 takes the others with it.
    let mut moved = start.clone();
    moved[3] += 1.2f64.ln();
    let mut set = base.clone();
    layout.unpack(&moved, &mut set);
    let (before, after) = (base.control_points[0].scale, set.control_points[0].scale);
    for c in 0..3 {
        assert!(
            (after[c] / before[c] - 1.2).abs() < 1e-12,
            "{before:?} -> {after:?}"
        );
    }
    for levels in [None, Some(Levels::Crest)] {
        let mut problem =
            sine_problem(&obs, layout.clone(), base.clone(), levels.is_none(), levels);
        problem.textures = textures.clone();
        problem.turbulence_on = true;
        let (r, j) = problem.jacobian(&start);
        assert!(r.iter().all(|v| v.is_finite()) && r.len() > 100);
        let worst = richardson_worst(&problem, &start);
        assert!(worst < 1e-6, "{levels:?}: {worst}");
        // Against every scale a parameter of its own: the followed column is the sum of
        // the three, and the noise makes the along-vein two matter.
        let own = Layout::new(&fields, 3);
        let mut apart = sine_problem(&obs, own.clone(), base.clone(), levels.is_none(), levels);
        apart.textures = textures.clone();
        apart.turbulence_on = true;
        let (_, j_apart) = apart.jacobian(&own.pack(&base));
        let (across, along) = (j_apart.column(3), j_apart.column(4) + j_apart.column(5));
        let summed = across + &along;
        let size = summed.amax();
        assert!((summed - j.column(3)).amax() < 1e-9 * size, "{levels:?}");
        assert!(along.amax() > 1e-3 * across.amax(), "{levels:?}");
    }
}

#[test]
fn the_far_field_gives_the_exact_residuals_and_a_jacobian_of_the_k_nearest() {
    let dir = tempfile::tempdir().unwrap();
    sphere_scene(dir.path(), SINE, r#"{"annotations": {"jitter_px": 0.3}}"#);
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let dataset = Dataset::load(&data).unwrap();
    let truth = dataset.truth.clone().unwrap();
    let settings = SamplingSettings {
        spacing_px: 4.0,
        level_stride: 1,
        max_view_angle_deg: 75.0,
    };
    let observations = |nearest: usize| {
        Observations::new(&dataset, &Weighting::of_set(&truth, nearest), &settings)
    };
    let (all, two) = (observations(0), observations(2));
    assert!(two.direction_weights.neglected_measured_mean > 0.01);
    let layout = Layout::new(&[FitField::Rotation, FitField::Scale], 3);
    let mut base = truth.clone();
    for p in &mut base.control_points {
        p.rotation[1] += 7.0;
        p.scale[0] *= 1.05;
    }
    let start = layout.pack(&base);
    let problem = |obs, far: bool| {
        let mut p = sine_problem(obs, layout.clone(), base.clone(), true, Some(Levels::Crest));
        p.nearest = if std::ptr::eq(obs, &all) { 0 } else { 2 };
        if far { p.with_far_field() } else { p }
    };
    let (exact, truncated, far) = (
        problem(&all, false),
        problem(&two, false),
        problem(&two, true),
    );
    assert!(
        problem(&all, true).far_field.is_none(),
        "nothing left out, no far field"
    );
    let residuals = |p: &GeometricProblem, x: &nalgebra::DVector<f64>| p.jacobian(x).0;
    // At the start the far field makes the residuals the exact model's.
    let r = residuals(&exact, &start);
    let scale = r.amax();
    assert!((residuals(&far, &start) - &r).amax() < 1e-9 * scale);
    let off = (residuals(&truncated, &start) - &r).amax();
    assert!(off > 1e-3 * scale, "{off}");
    // A step away, still far closer than the K nearest alone.
    let mut moved = start.clone();
    for j in 0..3 {
        moved[j * layout.per_point() + 2] += 0.03;
    }
    let r = residuals(&exact, &moved);
    let far_off = (residuals(&far, &moved) - &r).amax();
    let truncated_off = (residuals(&truncated, &moved) - &r).amax();
    assert!(far_off < 0.1 * truncated_off, "{far_off} {truncated_off}");
    // The far field is held: the Jacobian is its residuals' own, the K nearest's columns.
    let (r, j) = far.jacobian(&moved);
    let h = 1e-6;
    for k in 0..moved.len() {
        let (mut plus, mut minus) = (moved.clone(), moved.clone());
        plus[k] += h;
        minus[k] -= h;
        let column = (residuals(&far, &plus) - residuals(&far, &minus)) / (2.0 * h);
        let error = (&column - j.column(k)).amax();
        assert!(error < 1e-5 * column.amax().max(1.0), "{k}: {error}");
    }
    assert_eq!(r.len(), j.nrows());
}

#[test]
fn the_k_nearest_with_their_far_field_fit_as_closely_as_every_weight() {
    let fit = |nearest: u32| {
        let project = format!(
            r#"{{"fit": ["rotation", "scale", "colour1", "colour2"], "solver": {{"nearest": {nearest}}}}}"#
        );
        let (truth, fitted, summary) = round_trip(SINE, &project);
        (median(&axis_errors(&truth, &fitted)), summary)
    };
    let (exact, _) = fit(0);
    let (two, summary) = fit(2);
    assert_eq!(summary["observations"]["nearest"], 2);
    assert!(
        summary["observations"]["neglected_weight"]["measured_mean"]
            .as_f64()
            .unwrap()
            > 0.01
    );
    // The truncated model's own bias: 0.018° against 0.001° (0.009° before the directions
    // held their rotations near the start, from another start's end at a higher cost).
    assert!(two < 1.5 * exact + 0.03, "{two}° against {exact}°");
}

#[test]
fn the_cost_around_a_control_point_moves_as_the_whole_cost_does() {
    let (truth, obs) = sine_sphere_samples();
    let layout = Layout::new(&[FitField::Rotation, FitField::Scale], 3);
    let mut problem = sine_problem(&obs, layout, truth.clone(), true, Some(Levels::Free));
    problem.settings.smoothness_weight = 1.0;
    problem.neighbours = vec![(0, 1), (1, 2)];
    let x0 = problem.layout.pack(&truth);
    let whole = cost(&problem, &x0);
    // Every stroke: the same cost.
    let all: Vec<usize> = (0..obs.strokes.len()).collect();
    let every = obs.subset(&all);
    assert_eq!(cost(&problem.around(&every, 1), &x0), whole);
    for threshold in [0.0, 0.3] {
        let around = obs.strokes_around(threshold);
        for (j, strokes) in around.iter().enumerate() {
            let local_obs = obs.subset(strokes);
            let local = problem.around(&local_obs, j);
            let mut x1 = x0.clone();
            x1[j * 6 + 1] += 0.2;
            x1[j * 6 + 3] += 0.1;
            let change = cost(&problem, &x1) - whole;
            let local_change = cost(&local, &x1) - cost(&local, &x0);
            assert!(change.abs() > 1e-3 * whole, "{change}");
            if threshold == 0.0 {
                // Exact weights reach every stroke.
                assert_eq!(strokes.len(), obs.strokes.len());
                assert!(
                    (change - local_change).abs() <= 1e-12 * whole,
                    "{change} {local_change}"
                );
            } else {
                // Strokes below 0.3 left out: fewer, and most of the change.
                assert!(strokes.len() < obs.strokes.len(), "{j}: {}", strokes.len());
                assert!(
                    (change - local_change).abs() < 0.2 * change.abs(),
                    "{j}: {change} {local_change}"
                );
            }
        }
    }
}

#[test]
fn residuals_vanish_at_the_truth_on_noise_free_data() {
    let dir = tempfile::tempdir().unwrap();
    sphere_scene(dir.path(), SINE, r#"{"annotations": {"jitter_px": 0}}"#);
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let (truth, obs) = truth_and_samples(&data);
    for (directions, levels) in [
        (true, None),
        (false, Some(Levels::Crest)),
        (false, Some(Levels::Free)),
    ] {
        let layout = Layout::new(&[FitField::Rotation, FitField::Scale], 3);
        let start = layout.pack(&truth);
        let problem = sine_problem(&obs, layout, truth.clone(), directions, levels);
        let (r, _) = problem.jacobian(&start);
        let mut v: Vec<f64> = r.iter().map(|x| x.abs()).collect();
        v.sort_by(f64::total_cmp);
        let (median, p95) = (v[v.len() / 2], v[v.len() * 95 / 100]);
        if directions {
            // Strokes a few pixels apart follow the smooth surface, not each facet: a
            // doubled-angle distance of 0.02 is 0.6°.
            assert!(median < 0.02 && p95 < 0.15, "{median} {p95}");
        } else {
            assert!(v[v.len() - 1] < 1e-9, "{levels:?}: {}", v[v.len() - 1]);
        }
    }
}

/// The vein-normal axis R e_x of a rotation in degrees.
fn axis(rotation: [f64; 3]) -> glam::DVec3 {
    let r = rotation.map(f64::to_radians);
    glam::DVec3::new(
        r[2].cos() * r[1].cos(),
        r[2].sin() * r[1].cos(),
        -r[1].sin(),
    )
}

/// Angles between true and fitted vein-normal axes, degrees, per control point.
fn axis_errors(truth: &tcf::tcf::ControlSet, fitted: &tcf::tcf::ControlSet) -> Vec<f64> {
    truth
        .control_points
        .iter()
        .zip(&fitted.control_points)
        .map(|(t, f)| {
            axis(t.rotation)
                .dot(axis(f.rotation))
                .abs()
                .min(1.0)
                .acos()
                .to_degrees()
        })
        .collect()
}

fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Runs `tcf fit --quiet` on `data` into `out`, which must succeed; returns the summary.
fn fit_quietly(data: &Path, out: &Path) -> serde_json::Value {
    let o = Command::new(TCF)
        .args(["fit", "--quiet", "-o"])
        .arg(out)
        .arg(data)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}

/// Simulates the sphere scene with `controls` and `project`, fits it with `tcf fit`, and
/// returns the truth, the fitted set and the summary.
fn round_trip(
    controls: &str,
    project: &str,
) -> (
    tcf::tcf::ControlSet,
    tcf::tcf::ControlSet,
    serde_json::Value,
) {
    let (truth, fitted, summary, _) = round_trip_with_record(controls, project);
    (truth, fitted, summary)
}

/// [`round_trip`], with the simulation's record of which strokes are outliers.
fn round_trip_with_record(
    controls: &str,
    project: &str,
) -> (
    tcf::tcf::ControlSet,
    tcf::tcf::ControlSet,
    serde_json::Value,
    serde_json::Value,
) {
    let dir = tempfile::tempdir().unwrap();
    sphere_scene(dir.path(), controls, project);
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let out = dir.path().join("fit");
    let summary = fit_quietly(&data, &out);
    let truth = tcf::tcf::ControlSet::read(&data.join("truth.json")).unwrap();
    let fitted = tcf::tcf::ControlSet::read(&out.join("controls.json")).unwrap();
    let simulation =
        serde_json::from_str(&std::fs::read_to_string(data.join("simulation.json")).unwrap())
            .unwrap();
    (truth, fitted, summary, simulation)
}

#[test]
fn directions_alone_find_the_vein_normals_from_the_default_start() {
    // Jitter 0.3 px on vertices 6 px apart: about 2° of direction noise.
    let (truth, fitted, summary) = round_trip(
        TURNED,
        r#"{"fit": ["rotation"], "annotations": {"jitter_px": 0.3, "max_strokes": 40}}"#,
    );
    let errors = axis_errors(&truth, &fitted);
    assert!(median(&errors) <= 1.0, "{errors:?}");
    assert_eq!(summary["converged"], true);
    // The roll about a sine's vein normal is unseen: reported, with no uncertainty.
    let unobservable = summary["unobservable"].as_array().unwrap();
    for j in 0..3 {
        assert!(
            unobservable
                .iter()
                .any(|u| u["control_point"] == j && u["field"] == "rotation"),
            "{unobservable:?}"
        );
    }
    for p in &fitted.control_points {
        assert!(p.rotation.iter().all(|a| a.is_finite()));
    }
}

#[test]
fn the_samples_are_thinned_to_the_budgets_the_project_sets() {
    let dir = tempfile::tempdir().unwrap();
    let project = r#"{"solver": {"max_colour_samples": 2000, "max_direction_samples": 100,
        "max_level_samples": 60}}"#;
    sphere_scene(dir.path(), TURNED, project);
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let mut dataset = Dataset::load(&data).unwrap();
    let length: f64 = dataset
        .photos
        .iter()
        .flat_map(|p| &p.strokes)
        .flat_map(|s| s.windows(2))
        .map(|c| c[0].distance(c[1]))
        .sum();
    // Three 320 × 240 photographs: 3 · ⌈320/s⌉ · ⌈240/s⌉ is 2 304 at s = 10, 1 980 at 11.
    assert_eq!(tcf::fit::colours::colour_stride(&dataset), 11);
    let vertices: usize = dataset
        .photos
        .iter()
        .flat_map(|p| &p.strokes)
        .map(Vec::len)
        .sum();
    let sampling = SamplingSettings::of_dataset(&dataset);
    assert!((sampling.spacing_px - length / 100.0).abs() < 1e-9 * length);
    assert!(sampling.spacing_px > 4.0, "{}", sampling.spacing_px);
    // A stride that keeps every k-th vertex and each stroke's last within the budget, or
    // two a stroke where even those are more.
    let level_stride = sampling.level_stride;
    assert!(level_stride > 1, "{vertices} vertices");
    // Budgets that do not bind, or none, leave the project's own spacing and stride.
    dataset.project.solver.max_colour_samples = 0;
    dataset.project.solver.max_direction_samples = 1_000_000;
    dataset.project.solver.max_level_samples = 0;
    assert_eq!(tcf::fit::colours::colour_stride(&dataset), 4);
    assert_eq!(SamplingSettings::of_dataset(&dataset).spacing_px, 4.0);
    assert_eq!(SamplingSettings::of_dataset(&dataset).level_stride, 1);
    dataset.project.solver.max_colour_samples = 1;
    assert_eq!(
        tcf::fit::colours::colour_stride(&dataset),
        320,
        "one point a photograph"
    );

    let out = dir.path().join("fit");
    let summary = fit_quietly(&data, &out);
    let observations = &summary["observations"];
    assert_eq!(observations["colour_stride_px"], 11);
    assert!(observations["colour_samples"].as_u64().unwrap() <= 2000);
    let strokes = observations["strokes"].as_u64().unwrap();
    let directions = observations["direction_samples"].as_u64().unwrap();
    assert!(directions <= 100 + strokes, "{directions} samples");
    // Every k-th vertex and each stroke's last (level samples that miss the mesh drop).
    assert_eq!(observations["level_stride"], level_stride);
    let levels = observations["level_samples"].as_u64().unwrap();
    assert!(levels <= 60.max(2 * strokes), "{levels} samples");
    let truth = tcf::tcf::ControlSet::read(&data.join("truth.json")).unwrap();
    let fitted = tcf::tcf::ControlSet::read(&out.join("controls.json")).unwrap();
    let errors = axis_errors(&truth, &fitted);
    assert!(median(&errors) <= 2.0, "{errors:?}");
}

/// Every vein stroke of the labelme files in `annotations` drawn `copies` times, each copy's
/// vertices moved by up to ±`jitter_px` (a fixed pattern, not random).
fn draw_every_stroke_again(annotations: &Path, copies: usize, jitter_px: f64) {
    for entry in std::fs::read_dir(annotations).unwrap() {
        let path = entry.unwrap().path();
        let mut file: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        let shapes = file["shapes"].as_array().unwrap().clone();
        let mut drawn = Vec::new();
        for (s, shape) in shapes.into_iter().enumerate() {
            let vein = shape["label"] == "vein";
            drawn.push(shape.clone());
            for copy in 1..if vein { copies } else { 1 } {
                let mut again = shape.clone();
                for (k, point) in again["points"]
                    .as_array_mut()
                    .unwrap()
                    .iter_mut()
                    .enumerate()
                {
                    let phase = (s * 31 + copy * 17 + k * 7) as f64;
                    let (dx, dy) = (phase.sin() * jitter_px, (1.3 * phase).cos() * jitter_px);
                    let (x, y) = (point[0].as_f64().unwrap(), point[1].as_f64().unwrap());
                    *point = serde_json::json!([x + dx, y + dy]);
                }
                drawn.push(again);
            }
        }
        file["shapes"] = serde_json::Value::Array(drawn);
        std::fs::write(&path, file.to_string()).unwrap();
    }
}

#[test]
fn a_vein_drawn_many_times_counts_once() {
    let dir = tempfile::tempdir().unwrap();
    sphere_scene(
        dir.path(),
        TURNED,
        r#"{"fit": ["rotation", "scale"], "annotations": {"jitter_px": 0.3, "max_strokes": 25}}"#,
    );
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let once = fit_quietly(&data, &dir.path().join("once"));
    let strokes = once["observations"]["strokes"].as_u64().unwrap();
    assert_eq!(once["observations"]["merged_strokes"], 0, "{once}");
    // Four annotators more, each within a pixel of the first.
    draw_every_stroke_again(&data.join("annotations"), 5, 1.0);
    let out = dir.path().join("five");
    let five = fit_quietly(&data, &out);
    let observations = &five["observations"];
    assert_eq!(observations["strokes"].as_u64().unwrap(), 5 * strokes);
    assert_eq!(
        observations["merged_strokes"].as_u64().unwrap(),
        4 * strokes
    );
    // As many samples as the veins drawn once give (the mean tracing is as long, to a
    // sample a stroke).
    let samples = |s: &serde_json::Value, kind: &str| s["observations"][kind].as_i64().unwrap();
    for kind in ["direction_samples", "level_samples"] {
        let (a, b) = (samples(&once, kind), samples(&five, kind));
        assert!(
            (a - b).abs() <= strokes as i64,
            "{kind}: {a} once, {b} five times"
        );
    }
    // The same fit, and every copy of an unexplained stroke unexplained with it.
    let truth = tcf::tcf::ControlSet::read(&data.join("truth.json")).unwrap();
    let fitted = tcf::tcf::ControlSet::read(&out.join("controls.json")).unwrap();
    let errors = axis_errors(&truth, &fitted);
    assert!(median(&errors) <= 1.0, "{errors:?}");
    let unexplained = |s: &serde_json::Value| s["verdict"]["unexplained_strokes"].as_u64().unwrap();
    assert_eq!(unexplained(&five) % 5, 0, "{}", five["verdict"]);
    assert_eq!(five["verdict"]["strokes"].as_u64().unwrap(), 5 * strokes);
    assert_eq!(five["verdict"]["explained"], true, "{}", five["verdict"]);
    // Merging nothing, the copies count apart (and every sample of each is taken).
    let project = r#"{"fit": ["rotation", "scale"], "solver": {"same_vein_px": 0}}"#;
    std::fs::write(data.join("project.json"), project).unwrap();
    let apart = fit_quietly(&data, &dir.path().join("apart"));
    assert_eq!(apart["observations"]["merged_strokes"], 0);
    assert!(samples(&apart, "direction_samples") > 4 * samples(&once, "direction_samples"));
}

#[test]
fn a_set_of_sine_and_stripes_fits_from_the_default_start() {
    // TURNED with its second point striped: the ids blend by their summed weights, and
    // both put their crests at phase ¼ (stripes of duty ½), so the crests stage serves.
    let mixed = TURNED.replacen(
        r#""position": [-0.5, 0.87, 0], "texture": "sine""#,
        r#""position": [-0.5, 0.87, 0], "texture": "stripes""#,
        1,
    );
    assert_ne!(mixed, TURNED);
    let (truth, fitted, summary) = round_trip(
        &mixed,
        r#"{"fit": ["rotation", "scale", "colour1", "colour2"], "annotations": {"jitter_px": 0.3, "max_strokes": 40}}"#,
    );
    assert_eq!(
        fitted.control_points[1].texture,
        tcf::texture::TextureKind::Stripes
    );
    let errors = axis_errors(&truth, &fitted);
    assert!(median(&errors) <= 1.0, "{errors:?}");
    for (t, f) in truth.control_points.iter().zip(&fitted.control_points) {
        let error = (f.scale[0] / t.scale[0] - 1.0).abs();
        assert!(error < 0.02, "{} vs {}", f.scale[0], t.scale[0]);
    }
    assert_eq!(summary["converged"], true, "{summary}");
}

#[test]
fn a_mixed_set_is_refused_what_it_cannot_fit() {
    let dir = tempfile::tempdir().unwrap();
    // Sine and wood: crests at phase ¼ and 0.
    let wood = TURNED.replacen(r#""texture": "sine""#, r#""texture": "wood""#, 1);
    sphere_scene(dir.path(), &wood, r#"{"annotations": {"max_strokes": 10}}"#);
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let fit = |project: &str| {
        std::fs::write(data.join("project.json"), project).unwrap();
        let o = Command::new(TCF)
            .args(["fit", "--quiet", "-o"])
            .arg(dir.path().join("fit"))
            .arg(&data)
            .output()
            .unwrap();
        (
            o.status.success(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let (ok, message) = fit(r#"{"fit": ["rotation"]}"#);
    assert!(
        !ok && message.contains("controls.json") && message.contains("\"free\""),
        "{message}"
    );
    let (ok, message) = fit(r#"{"fit": ["rotation", "position"], "solver": {"levels": "free"}}"#);
    assert!(
        !ok && message.contains("project.json") && message.contains("fit"),
        "{message}"
    );
    // Free levels fit it.
    let (ok, message) = fit(r#"{"fit": ["rotation"], "solver": {"levels": "free"}}"#);
    assert!(ok, "{message}");
}

#[test]
fn veins_at_a_shallow_angle_to_the_surface_are_found_from_the_default_start() {
    // SINE's first vein normal is 35° from the sphere's normal there (the veins cut the
    // surface at a shallow angle), which the strokes' scatter reads as one across the
    // surface: from there and from the robust axes the directions end at 35 and 45 times
    // the truth's cost (376 and 486 against 10.7, axes up to 63° off). The lattice of axes
    // searched point by point finds the truth's minimum.
    let (truth, fitted, summary) = round_trip(
        SINE,
        r#"{"fit": ["rotation"], "annotations": {"jitter_px": 0.3, "max_strokes": 40}}"#,
    );
    let errors = axis_errors(&truth, &fitted);
    assert!(errors.iter().all(|e| *e < 0.1), "{errors:?}");
    assert_eq!(summary["converged"], true, "{summary}");
}

#[test]
fn noise_free_data_give_the_truth_to_solver_tolerance() {
    let (truth, fitted, summary) = round_trip(
        TURNED,
        r#"{"fit": ["rotation", "scale"], "annotations": {"jitter_px": 0, "max_strokes": 40}}"#,
    );
    let errors = axis_errors(&truth, &fitted);
    assert!(errors.iter().all(|e| *e < 0.01), "{errors:?}");
    for (t, f) in truth.control_points.iter().zip(&fitted.control_points) {
        assert!(
            (f.scale[0] / t.scale[0] - 1.0).abs() < 1e-4,
            "{} vs {}",
            f.scale[0],
            t.scale[0]
        );
    }
    assert_eq!(summary["converged"], true, "{summary}");
}

/// CIE L*a*b* (D65) of an sRGB colour.
fn lab(srgb: [f64; 3]) -> [f64; 3] {
    let [r, g, b] = srgb.map(tcf::colour::srgb_to_linear);
    let x = (0.4124 * r + 0.3576 * g + 0.1805 * b) / 0.95047;
    let y = 0.2126 * r + 0.7152 * g + 0.0722 * b;
    let z = (0.0193 * r + 0.1192 * g + 0.9505 * b) / 1.08883;
    let f = |t: f64| {
        if t > 0.008856 {
            t.cbrt()
        } else {
            7.787 * t + 16.0 / 116.0
        }
    };
    [
        116.0 * f(y) - 16.0,
        500.0 * (f(x) - f(y)),
        200.0 * (f(y) - f(z)),
    ]
}

fn delta_e(a: [f64; 3], b: [f64; 3]) -> f64 {
    let (a, b) = (lab(a), lab(b));
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[test]
fn scales_and_colours_come_back_with_the_veins() {
    let (truth, fitted, summary) = round_trip(
        TURNED,
        r#"{"photos": {"noise_sigma": 0.01}, "annotations": {"jitter_px": 0.3, "max_strokes": 40}}"#,
    );
    assert_eq!(summary["converged"], true);
    assert!(median(&axis_errors(&truth, &fitted)) <= 1.0);
    // The errors are of the size the Cramér–Rao bound at the truth allows.
    let z = summary["against_truth"]["rms_z"].as_f64().unwrap();
    assert!(z > 0.1 && z < 3.0, "RMS z {z}");
    for (t, f) in truth.control_points.iter().zip(&fitted.control_points) {
        let scale = (f.scale[0] / t.scale[0] - 1.0).abs();
        assert!(scale <= 0.02, "scale {} against {}", f.scale[0], t.scale[0]);
        let (e1, e2) = (delta_e(t.colour1, f.colour1), delta_e(t.colour2, f.colour2));
        assert!(
            e1 <= 2.0 && e2 <= 2.0,
            "ΔE {e1}, {e2}: {:?} {:?}",
            f.colour1,
            f.colour2
        );
        let u = f.uncertainty.as_ref().unwrap();
        assert!(
            u.colour1
                .unwrap()
                .iter()
                .all(|s| s.is_some_and(|s| s > 0.0 && s < 0.1))
        );
        // The scales along the veins are unseen: held in their start ratio (1 : 1 : 1) to
        // the period the strokes first showed, with no uncertainty.
        let s = u.scale.unwrap();
        assert!(s[0].is_some() && s[1].is_none() && s[2].is_none(), "{s:?}");
        assert_eq!(f.scale[1], f.scale[2]);
        assert!((f.scale[1] / f.scale[0] - 1.0).abs() < 0.3, "{:?}", f.scale);
    }
    let unobservable = summary["unobservable"].as_array().unwrap();
    for j in 0..3 {
        for c in [1, 2] {
            assert!(
                unobservable.iter().any(|u| u["control_point"] == j
                    && u["field"] == "scale"
                    && u["component"] == c),
                "{unobservable:?}"
            );
        }
    }
}

#[test]
fn the_photographs_pixels_sharpen_the_geometry_the_strokes_found() {
    let project = |weight: &str| {
        format!(
            r#"{{"photos": {{"noise_sigma": 0.01}}, "annotations": {{"jitter_px": 0.3, "max_strokes": 40}},
                "solver": {{"photometric_weight": {weight}}}}}"#
        )
    };
    let (truth, strokes_only, summary) = round_trip(TURNED, &project("0"));
    assert!(
        summary["stages"]
            .as_array()
            .unwrap()
            .iter()
            .all(|s| s["name"] != "pixels 1")
    );
    let (_, with_pixels, summary) = round_trip(TURNED, &project("1"));
    let stages = summary["stages"].as_array().unwrap();
    assert!(stages.iter().any(|s| s["name"] == "pixels 1"), "{stages:?}");
    assert_eq!(summary["converged"], true);
    let (a, b) = (
        median(&axis_errors(&truth, &strokes_only)),
        median(&axis_errors(&truth, &with_pixels)),
    );
    assert!(
        b <= 0.5 * a,
        "axis {a}° from the strokes, {b}° with the pixels"
    );
    let scale_error = |set: &tcf::tcf::ControlSet| {
        let e: Vec<f64> = truth
            .control_points
            .iter()
            .zip(&set.control_points)
            .map(|(t, f)| (f.scale[0] / t.scale[0] - 1.0).abs())
            .collect();
        median(&e)
    };
    assert!(scale_error(&with_pixels) <= scale_error(&strokes_only));
    // The bound now includes the pixels, and the errors still match it.
    let z = summary["against_truth"]["rms_z"].as_f64().unwrap();
    assert!(z > 0.1 && z < 3.0, "RMS z {z}");
}

#[test]
fn a_robust_loss_withstands_wrong_strokes_and_least_squares_does_not() {
    let annotations =
        r#""annotations": {"jitter_px": 0.3, "max_strokes": 40, "outlier_fraction": 0.1}"#;
    let (truth, robust, summary, record) = round_trip_with_record(
        TURNED,
        &format!(r#"{{"fit": ["rotation", "scale"], {annotations}}}"#),
    );
    let (_, plain, _) = round_trip(
        TURNED,
        &format!(
            r#"{{"fit": ["rotation", "scale"], {annotations}, "solver": {{"loss": "linear"}}}}"#
        ),
    );
    let (robust_axis, plain_axis) = (
        median(&axis_errors(&truth, &robust)),
        median(&axis_errors(&truth, &plain)),
    );
    let scale_error = |set: &tcf::tcf::ControlSet| {
        let e: Vec<f64> = truth
            .control_points
            .iter()
            .zip(&set.control_points)
            .map(|(t, f)| (f.scale[0] / t.scale[0] - 1.0).abs())
            .collect();
        median(&e)
    };
    assert!(robust_axis <= 1.0, "{robust_axis}");
    assert!(scale_error(&robust) <= 0.02);
    assert!(
        plain_axis > 2.0 * robust_axis,
        "{plain_axis}° against {robust_axis}°"
    );
    // The strokes the fit flags as unexplained are the wrong ones.
    let (mut flagged, mut outliers, mut wrongly) = (0, 0, 0);
    let photos = summary["photos"].as_array().unwrap();
    for (photo, simulated) in photos.iter().zip(record["photos"].as_array().unwrap()) {
        let kinds = simulated["strokes"].as_array().unwrap();
        outliers += kinds.iter().filter(|k| *k == "outlier").count();
        for i in photo["unexplained_strokes"].as_array().unwrap() {
            if kinds[i.as_u64().unwrap() as usize] == "outlier" {
                flagged += 1;
            } else {
                wrongly += 1;
            }
        }
        assert!(
            photo["direction_deg"]["median"].as_f64().unwrap() < 10.0,
            "{photo}"
        );
    }
    assert!(
        outliers > 0 && 2 * flagged >= outliers,
        "{flagged} of {outliers} flagged"
    );
    assert!(wrongly <= 1, "{wrongly} good strokes flagged");
}

#[test]
fn a_winding_of_720_degrees_is_recovered_not_folded_back() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("mesh.obj"),
        "v -3.5 -1.2 0\nv 3.5 -1.2 0\nv 3.5 1.2 0\nv -3.5 1.2 0\nf 1 2 3 4\n",
    )
    .unwrap();
    std::fs::write(
        dir.path().join("cameras.txt"),
        "1 PINHOLE 400 160 250 250 200 80\n",
    )
    .unwrap();
    // Straight down from z = 5: R = rotation by 180° about x.
    std::fs::write(
        dir.path().join("images.txt"),
        "1 0 1 0 0 0 0 5 1 top.png\n\n",
    )
    .unwrap();
    std::fs::write(
        dir.path().join("controls.json"),
        r#"{"order": 2, "radius": 3, "control_points": [
          {"position": [-3, 0, 0], "texture": "sine", "scale": [0.5, 1, 1], "rotation": [0, 0, 0]},
          {"position": [3, 0, 0], "texture": "sine", "scale": [0.5, 1, 1], "rotation": [0, 0, 720]}]}"#,
    )
    .unwrap();
    std::fs::write(
        dir.path().join("project.json"),
        r#"{"fit": ["rotation"], "annotations": {"jitter_px": 0.2, "max_strokes": 60}}"#,
    )
    .unwrap();
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let out = dir.path().join("fit");
    let o = Command::new(TCF)
        .arg("fit")
        .arg(&data)
        .arg("-o")
        .arg(&out)
        .arg("--quiet")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let fitted = tcf::tcf::ControlSet::read(&out.join("controls.json")).unwrap();
    let [a, b] = [0, 1].map(|j| fitted.control_points[j].rotation[2]);
    // The veins turn twice between the points: rz differs by 720°.
    assert!(((b - a).abs() - 720.0).abs() < 3.0, "rz {a}° and {b}°");
}

#[test]
fn a_control_point_nothing_sees_is_reported_and_left_alone() {
    // A fourth point 200 radii away: its weight is below 1e-9 everywhere on the sphere.
    let end = TURNED.rfind("]}").unwrap();
    let far = format!(
        r#"{}, {{"position": [0, 0, 200], "texture": "sine", "rotation": [10, 20, 30], "scale": [0.5, 1, 1]}}]}}"#,
        &TURNED[..end]
    );
    let (truth, fitted, summary) = round_trip(
        &far,
        r#"{"fit": ["rotation", "scale", "colour1", "colour2", "position"], "annotations": {"jitter_px": 0.3, "max_strokes": 40}}"#,
    );
    let start_point = &truth.control_points[3];
    let p = &fitted.control_points[3];
    // Rotation and scale of the unseen point stay at the start the simulation wrote
    // (defaults: the fields are fitted), its colours too; all reported, all `null`.
    assert_eq!(p.rotation, [0.0; 3]);
    assert_eq!(p.scale, [1.0; 3]);
    assert_eq!(p.position, start_point.position);
    let unobservable = summary["unobservable"].as_array().unwrap();
    for field in ["rotation", "scale", "colour1", "colour2", "position"] {
        assert!(
            unobservable
                .iter()
                .any(|u| u["control_point"] == 3 && u["field"] == field),
            "{field}: {unobservable:?}"
        );
    }
    let u = p.uncertainty.as_ref().unwrap();
    assert_eq!(u.rotation, Some([None; 3]));
    assert_eq!(u.colour1, Some([None; 3]));
    assert_eq!(u.position, Some([None; 3]));
    // The seen points are fitted as without it.
    assert!(median(&axis_errors(&truth, &fitted)[..3]) <= 1.0);
    let text = serde_json::to_string(&summary).unwrap();
    assert!(!text.contains("NaN") && !text.contains("inf"));
    assert_eq!(
        summary["observations"]["neglected_weight"]["bound_max"],
        0.0
    );

    // Keeping the three nearest points' weights leaves the far one out everywhere: the
    // same fit, and the weight left out is reported as next to nothing.
    let (_, nearest, summary) = round_trip(
        &far,
        r#"{"fit": ["rotation", "scale"], "annotations": {"jitter_px": 0.3, "max_strokes": 40}, "solver": {"nearest": 3}}"#,
    );
    assert_eq!(summary["observations"]["nearest"], 3);
    let neglected = &summary["observations"]["neglected_weight"];
    assert!(
        neglected["measured_max"].as_f64().unwrap() < 1e-6,
        "{neglected}"
    );
    assert!(
        neglected["measured_max"].as_f64().unwrap() <= neglected["bound_max"].as_f64().unwrap()
    );
    let errors = axis_errors(&truth, &nearest);
    assert!(median(&errors[..3]) <= 1.0, "{errors:?}");

    // A smoothness prior ties the unseen point to its neighbours: it moves, and is seen.
    let (_, smooth, summary) = round_trip(
        &far,
        r#"{"fit": ["rotation"], "annotations": {"jitter_px": 0.3, "max_strokes": 40}, "solver": {"smoothness_weight": 1.0}}"#,
    );
    let p = &smooth.control_points[3];
    assert_ne!(p.rotation, [0.0; 3]);
    let unobservable = summary["unobservable"].as_array().unwrap();
    assert!(
        !unobservable
            .iter()
            .any(|u| u["control_point"] == 3 && u["field"] == "rotation" && u["component"] != 0),
        "{unobservable:?}"
    );
    assert!(p.rotation.iter().all(|a| a.is_finite()));
}

#[test]
fn positions_placed_off_by_a_tenth_of_a_radius_are_fitted_when_asked() {
    let dir = tempfile::tempdir().unwrap();
    sphere_scene(
        dir.path(),
        TURNED,
        r#"{"annotations": {"jitter_px": 0.3, "max_strokes": 40}}"#,
    );
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    // The user's points 0.125 radii from where the texture's attributes are.
    let path = data.join("controls.json");
    let mut start = tcf::tcf::ControlSet::read(&path).unwrap();
    for (j, p) in start.control_points.iter_mut().enumerate() {
        p.position[j % 3] += 0.1;
        p.position[(j + 1) % 3] -= 0.075;
    }
    std::fs::write(&path, serde_json::to_string(&start).unwrap()).unwrap();
    let truth = tcf::tcf::ControlSet::read(&data.join("truth.json")).unwrap();
    let fit = |fields: &str| {
        let project = data.join("project.json");
        let mut value: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&project).unwrap()).unwrap();
        value["fit"] = serde_json::from_str(fields).unwrap();
        std::fs::write(&project, value.to_string()).unwrap();
        let out = dir.path().join("fit");
        fit_quietly(&data, &out);
        tcf::tcf::ControlSet::read(&out.join("controls.json")).unwrap()
    };
    let moved = fit(r#"["rotation", "scale", "colour1", "colour2", "position"]"#);
    for (t, f) in truth.control_points.iter().zip(&moved.control_points) {
        let distance =
            glam::DVec3::from_array(t.position).distance(glam::DVec3::from_array(f.position));
        assert!(distance < 0.01, "{:?} against {:?}", f.position, t.position);
        let sigma = f.uncertainty.as_ref().unwrap().position.unwrap();
        assert!(
            sigma.iter().all(|s| s.is_some_and(|s| s > 0.0 && s < 0.05)),
            "{sigma:?}"
        );
    }
    let with_positions = median(&axis_errors(&truth, &moved));
    assert!(with_positions <= 0.2, "{with_positions}°");
    // Held where the user put them, the rotations make up for the misplaced weights, and
    // cannot.
    let held = fit(r#"["rotation", "scale", "colour1", "colour2"]"#);
    assert_eq!(
        held.control_points[0].position,
        start.control_points[0].position
    );
    let without = median(&axis_errors(&truth, &held));
    assert!(
        without > 5.0 * with_positions,
        "{without}° against {with_positions}°"
    );
}

#[test]
fn fit_writes_its_result_even_when_stopped_by_the_iteration_cap() {
    let dir = tempfile::tempdir().unwrap();
    sphere_scene(
        dir.path(),
        TURNED,
        r#"{"fit": ["rotation"], "solver": {"max_iterations": 1}}"#,
    );
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let run = |extra: &[&str], out: &str| {
        Command::new(TCF)
            .arg("fit")
            .arg(&data)
            .arg("-o")
            .arg(dir.path().join(out))
            .arg("--quiet")
            .args(extra)
            .output()
            .unwrap()
    };
    let o = run(&[], "capped");
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("capped/summary.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(summary["converged"], false);
    // The summary's termination is the last stage's, which may end on its tolerance in
    // its one iteration; the stages before it stopped at the cap.
    let capped = summary["stages"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| s["termination"] == "iteration_cap")
        .count();
    assert!(capped > 0, "{:#}", summary["stages"]);
    let controls = tcf::tcf::ControlSet::read(&dir.path().join("capped/controls.json")).unwrap();
    assert_eq!(controls.fit.as_ref().unwrap()["converged"], false);
    // --strict: the same files, and exit status 1.
    let o = run(&["--strict"], "strict");
    assert_eq!(o.status.code(), Some(1));
    assert!(dir.path().join("strict/controls.json").is_file());
}

#[test]
fn fit_rejects_what_it_cannot_fit_with_status_2() {
    let dir = tempfile::tempdir().unwrap();
    let checker = TURNED.replace("\"sine\"", "\"checker\"");
    sphere_scene(dir.path(), &checker, "{}");
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let o = Command::new(TCF)
        .arg("fit")
        .arg(&data)
        .arg("-o")
        .arg(dir.path().join("out"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let message = String::from_utf8_lossy(&o.stderr);
    assert!(
        message.contains("controls.json") && message.contains("checker"),
        "{message}"
    );
    assert!(!dir.path().join("out/controls.json").exists());
    // An annotation file whose size disagrees with its camera names both.
    let labelme = data.join("annotations/view0.json");
    let text = std::fs::read_to_string(&labelme)
        .unwrap()
        .replace("\"imageWidth\": 320", "\"imageWidth\": 321");
    std::fs::write(&labelme, text).unwrap();
    let o = Command::new(TCF)
        .arg("fit")
        .arg(&data)
        .arg("-o")
        .arg(dir.path().join("out"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let message = String::from_utf8_lossy(&o.stderr);
    assert!(
        message.contains("view0.json") && message.contains("320 × 240"),
        "{message}"
    );
}

#[test]
fn an_interrupted_fit_returns_its_start_marked_so() {
    let dir = tempfile::tempdir().unwrap();
    sphere_scene(dir.path(), TURNED, r#"{"fit": ["rotation", "scale"]}"#);
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let dataset = Dataset::load(&data).unwrap();
    let flag = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
    let control = tcf::fit::FitControl {
        interrupt: Some(flag),
        observer: None,
    };
    let outcome = tcf::fit::fit(&dataset, &control).unwrap();
    let s = &outcome.summary;
    assert!(!s.converged);
    assert_eq!(s.termination, Some(tcf::fit::lm::Termination::Interrupted));
    // Written as any fitted set: finite, and marked in its own `fit` object.
    let text = outcome.controls.to_json();
    assert!(text.contains("\"interrupted\"") && !text.contains("NaN"));
    tcf::tcf::ControlSet::from_json(&text, Path::new("controls.json")).unwrap();
}

#[test]
fn a_looser_tolerance_stops_the_stages_sooner() {
    let iterations = |project: &str| {
        let (_, _, summary) = round_trip(TURNED, project);
        assert_eq!(summary["converged"], true, "{project}");
        summary["stages"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["iterations"].as_u64().unwrap())
            .sum::<u64>()
    };
    let strict = iterations(r#"{"fit": ["rotation"]}"#);
    let loose = iterations(r#"{"fit": ["rotation"], "solver": {"tolerance": 0.01}}"#);
    assert!(
        loose < strict,
        "{loose} iterations at 1e-2, {strict} at the default 1e-6"
    );
}

#[test]
fn every_iterative_stage_accounts_for_its_time() {
    let dir = tempfile::tempdir().unwrap();
    sphere_scene(
        dir.path(),
        TURNED,
        r#"{"annotations": {"max_strokes": 20}}"#,
    );
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let out = dir.path().join("fit");
    let o = Command::new(TCF)
        .args(["fit", "--quiet", "--profile", "-o"])
        .arg(&out)
        .arg(&data)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(
        stderr.contains("taking the samples and their weights"),
        "{stderr}"
    );
    assert!(stderr.contains("whole fit"), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert!(summary["observations"]["seconds"].as_f64().unwrap() >= 0.0);
    let mut profiled = 0;
    for stage in summary["stages"].as_array().unwrap() {
        let Some(p) = stage.get("profile") else {
            assert!(stage["termination"].is_null(), "{stage}");
            continue;
        };
        profiled += 1;
        let part = |k: &str| p[k].as_f64().unwrap();
        let parts = [
            "residuals_seconds",
            "jacobian_seconds",
            "normal_equations_seconds",
            "factoring_seconds",
        ];
        assert!(parts.iter().all(|k| part(k) >= 0.0), "{p}");
        let sum: f64 = parts.iter().map(|k| part(k)).sum();
        assert!(sum <= stage["seconds"].as_f64().unwrap() + 1e-6, "{stage}");
        // One linearisation an iteration; a cost for the start and every step tried.
        let iterations = stage["iterations"].as_u64().unwrap();
        assert_eq!(p["linearisations"].as_u64().unwrap(), iterations);
        assert!(p["cost_evaluations"].as_u64().unwrap() > iterations, "{p}");
    }
    assert!(profiled >= 2, "{}", summary["stages"]);
}

/// `n` sine points on the unit sphere (Fibonacci lattice, radius half their spacing) whose
/// vein normals turn smoothly over it (`rz = 60 x + 40 y`, `ry = 30 z` degrees), with the
/// start's rotations moved off the truth by up to ±`off` degrees (seeded): the truth and
/// the start, as JSON.
fn many_turning_points(n: u32, off: f64, seed: u64) -> (String, String) {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let radius = 0.5 * (4.0 * std::f64::consts::PI / f64::from(n)).sqrt();
    let mut state = seed;
    // splitmix64: a uniform number in [−1, 1).
    let mut uniform = move || {
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    };
    let (mut truth, mut start) = (Vec::new(), Vec::new());
    for i in 0..n {
        let z = 1.0 - 2.0 * (f64::from(i) + 0.5) / f64::from(n);
        let r = (1.0 - z * z).sqrt();
        let (x, y) = (
            r * (golden * f64::from(i)).cos(),
            r * (golden * f64::from(i)).sin(),
        );
        let (ry, rz) = (30.0 * z, 60.0 * x + 40.0 * y);
        let point = |ry: f64, rz: f64| {
            format!(
                r#"{{"position": [{x}, {y}, {z}], "texture": "sine", "rotation": [0, {ry}, {rz}], "scale": [0.15, 0.15, 0.15]}}"#
            )
        };
        truth.push(point(ry, rz));
        start.push(point(ry + off * uniform(), rz + off * uniform()));
    }
    let set = |points: Vec<String>| {
        format!(
            r#"{{"order": 2, "radius": {radius}, "control_points": [{}]}}"#,
            points.join(",")
        )
    };
    (set(truth), set(start))
}

/// The unit sphere seen by twelve 640 × 480 cameras 3.5 away, spread over every side
/// (Fibonacci directions); `controls` and `project` as given.
fn sphere_seen_all_round(dir: &Path, controls: &str, project: &str) {
    let views: Vec<glam::DVec3> = (0..12)
        .map(|i| {
            let z = 1.0 - 2.0 * (f64::from(i) + 0.5) / 12.0;
            let a = std::f64::consts::PI * (3.0 - 5f64.sqrt()) * f64::from(i);
            let r = (1.0 - z * z).sqrt();
            3.5 * glam::DVec3::new(r * a.cos(), r * a.sin(), z)
        })
        .collect();
    crate::common::sphere_scene_seen_from(
        dir,
        controls,
        project,
        96,
        "1 PINHOLE 640 480 550 550 320 240",
        &views,
    );
}

#[test]
fn a_noisy_start_of_many_points_is_run_stiff_first_and_ends_in_a_lower_minimum() {
    // 300 points, few strokes each, every rotation off by its own error of up to 10°: the
    // errors' differences twist the veins between neighbours, and the directions' solve
    // from there stops in a minimum those twists leave. Run first at a stiff smoothness,
    // then at the project's own, it ends lower on the project's own cost and is kept.
    for seed in [1, 2] {
        let (truth_json, start_json) = many_turning_points(300, 10.0, seed);
        let dir = tempfile::tempdir().unwrap();
        sphere_seen_all_round(
            dir.path(),
            &truth_json,
            r#"{"fit": ["rotation"], "annotations": {"jitter_px": 0.5, "max_strokes": 100},
                "solver": {"nearest": 16, "global_start": false, "smoothness_weight": 1,
                           "photometric_weight": 0}}"#,
        );
        let data = dir.path().join("data");
        simulate(dir.path(), &data);
        std::fs::write(data.join("controls.json"), &start_json).unwrap();
        let out = dir.path().join("fit");
        let summary = fit_quietly(&data, &out);
        let stage = |name: &str| {
            summary["stages"]
                .as_array()
                .unwrap()
                .iter()
                .find(|s| s["name"].as_str().unwrap().starts_with(name))
                .unwrap_or_else(|| panic!("no stage {name}: {summary}"))
                .clone()
        };
        let plain = stage("directions (not kept)");
        let stiff = stage("directions at 1000× the smoothness");
        let continued = stage("directions after a stiff run");
        assert!(stiff["name"].as_str().unwrap().ends_with("(not kept)"));
        let (plain_cost, continued_cost) = (
            plain["end_cost"].as_f64().unwrap(),
            continued["end_cost"].as_f64().unwrap(),
        );
        assert!(
            continued_cost < 0.95 * plain_cost,
            "seed {seed}: {continued_cost} against {plain_cost}"
        );
        let truth = tcf::tcf::ControlSet::read(&data.join("truth.json")).unwrap();
        let start = tcf::tcf::ControlSet::read(&data.join("controls.json")).unwrap();
        let fitted = tcf::tcf::ControlSet::read(&out.join("controls.json")).unwrap();
        let (before, after) = (
            median(&axis_errors(&truth, &start)),
            median(&axis_errors(&truth, &fitted)),
        );
        assert!(after < 0.5 * before, "seed {seed}: {before}° → {after}°");
    }
}

/// The last accepted step's gain, a share of the cost before it, and the iterations of
/// stage `name` in a summary.
fn last_gain(summary: &serde_json::Value, name: &str) -> (f64, u64) {
    let stage = summary["stages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == name)
        .unwrap_or_else(|| panic!("no stage {name}: {:#}", summary["stages"]));
    let history: Vec<f64> = stage["cost_history"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_f64().unwrap())
        .collect();
    let [.., before, after] = history[..] else {
        panic!("{name} took no step: {history:?}");
    };
    (
        (before - after) / before,
        stage["iterations"].as_u64().unwrap(),
    )
}

#[test]
fn crests_and_plain_pixel_rounds_end_on_their_own_tolerances_where_the_pixels_refine() {
    // With the solver's tolerance at 1e-12, the crests followed by the pixel stage end
    // when a step gains less than 1e-5 of their cost, and a plain set's pixel rounds when
    // one gains less than 1e-4; without a pixel stage the crests run on to the solver's.
    // From the given start (no global start), so that the crests stage solves its own
    // crests rather than taking the ones the periods stage priced.
    let dir = tempfile::tempdir().unwrap();
    sphere_scene(
        dir.path(),
        TURNED,
        r#"{"fit": ["rotation", "scale"], "solver": {"tolerance": 1e-12, "global_start": false}}"#,
    );
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let refined = fit_quietly(&data, &dir.path().join("refined"));
    let (crest_gain, crest_iterations) = last_gain(&refined, "crests");
    assert!(
        (1e-12..1e-5).contains(&crest_gain),
        "the crests' last gain {crest_gain:e}"
    );
    let (pixel_gain, _) = last_gain(&refined, "pixels 1");
    assert!(
        (1e-12..1e-4).contains(&pixel_gain),
        "the first pixel round's last gain {pixel_gain:e}"
    );
    let path = data.join("project.json");
    let mut project: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    project["solver"]["photometric_weight"] = 0.0.into();
    std::fs::write(&path, project.to_string()).unwrap();
    let alone = fit_quietly(&data, &dir.path().join("alone"));
    let (alone_gain, alone_iterations) = last_gain(&alone, "crests");
    assert!(
        alone_gain < 1e-5,
        "the crests alone gained {alone_gain:e} last"
    );
    assert!(
        alone_iterations > crest_iterations,
        "the crests alone ran {alone_iterations} iterations, before the pixels \
         {crest_iterations}"
    );
}

#[test]
fn the_periods_pricing_crests_end_on_the_crests_tolerance_where_the_pixels_refine() {
    // With the global start the periods stage refines every end of the directions by the
    // crests before it compares them, and hands the chosen one's on as the crests stage:
    // with the solver's tolerance at 1e-12 and the pixel stage following, each of those
    // ends when a step gains less than 1e-5 of its cost.
    let dir = tempfile::tempdir().unwrap();
    sphere_scene(
        dir.path(),
        TURNED,
        r#"{"fit": ["rotation", "scale"], "solver": {"tolerance": 1e-12}}"#,
    );
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let summary = fit_quietly(&data, &dir.path().join("fit"));
    let names: Vec<String> = summary["stages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap().to_string())
        .collect();
    let mut priced: Vec<&str> = names
        .iter()
        .map(String::as_str)
        .filter(|n| n.starts_with("crests pricing"))
        .collect();
    assert!(
        !priced.is_empty(),
        "no end was priced on the crests: {names:?}"
    );
    priced.push("crests");
    for name in priced {
        let (gain, iterations) = last_gain(&summary, name);
        assert!(
            (1e-12..1e-5).contains(&gain),
            "{name}: the last gain {gain:e} after {iterations} iterations"
        );
    }
}
