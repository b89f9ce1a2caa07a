//! `report.html`: one self-contained page (images as data URLs, plots as inline SVG, no
//! script, no network) showing a verification to a person. Every number on it is in
//! metrics.json too.

use std::fmt::Write;

use base64::Engine;

use crate::colour::Rgb;
use crate::fit::verdict::Verdict;
use crate::project::FitField;
use crate::tcf::ControlPoint;
use crate::tcf::control_set::Uncertainty;

use super::svg::{Series, cost_plot, escape, histogram};
use super::{PhotoView, Verification, difference_colour};

const STYLE: &str = "
body { font: 14px/1.45 system-ui, sans-serif; margin: 1.5em auto; max-width: 1500px; padding: 0 1em; color: #222; }
h1 { font-size: 1.5em; margin-bottom: 0.2em; } h2 { margin-top: 1.8em; border-bottom: 1px solid #ccc; }
.sub { color: #666; margin-top: 0; word-break: break-all; }
.cards { display: flex; flex-wrap: wrap; gap: 0.8em; }
.card { border: 1px solid #ddd; border-radius: 6px; padding: 0.5em 0.9em; min-width: 10em; }
.card b { display: block; font-size: 1.35em; } .card span { color: #666; font-size: 0.9em; }
.bad { color: #b00020; } .good { color: #1b7a3a; }
.verdict { border: 2px solid currentColor; border-radius: 6px; padding: 0.5em 0.9em; }
table { border-collapse: collapse; margin: 0.6em 0; font-variant-numeric: tabular-nums; }
th, td { border: 1px solid #ddd; padding: 2px 7px; text-align: right; }
th { background: #f4f4f4; } td.l, th.l { text-align: left; }
td.unobs { background: #fff3cd; color: #7a5b00; }
.swatch { display: inline-block; width: 0.9em; height: 0.9em; border: 1px solid #888; vertical-align: -2px; margin-right: 4px; }
.panels { display: grid; grid-template-columns: repeat(3, 1fr); gap: 0.6em; }
.panels figure { margin: 0; } .panels img, .panels svg { width: 100%; height: auto; display: block; }
figcaption { color: #555; font-size: 0.9em; }
.plots { display: flex; flex-wrap: wrap; gap: 1em; } svg.plot { width: 480px; max-width: 100%; height: auto; }
.legend span { margin-right: 1.2em; }
";

fn data_url(mime: &str, bytes: &[u8]) -> String {
    format!(
        "data:{mime};base64,{}",
        base64::engine::general_purpose::STANDARD.encode(bytes)
    )
}

/// A number with `digits` decimals, or a dash.
fn number(value: Option<f64>, digits: usize) -> String {
    match value {
        Some(v) if v.is_finite() => format!("{v:.digits$}"),
        _ => "—".into(),
    }
}

fn hex(c: Rgb) -> String {
    let b = c.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8);
    format!("#{:02x}{:02x}{:02x}", b[0], b[1], b[2])
}

fn card(s: &mut String, value: &str, label: &str, class: &str) {
    let _ = write!(
        s,
        r#"<div class="card"><b class="{class}">{}</b><span>{}</span></div>"#,
        escape(value),
        escape(label)
    );
}

/// A field's cells: its values, each with ± σ, marked where the uncertainty is `null`.
fn triple_cells(s: &mut String, values: &[f64], sigma: Option<&[Option<f64>]>, digits: usize) {
    for (c, v) in values.iter().enumerate() {
        match sigma.map(|u| u[c]) {
            Some(Some(sd)) => {
                let _ = write!(s, "<td>{v:.digits$} ± {sd:.digits$}</td>");
            }
            Some(None) => {
                let _ = write!(
                    s,
                    r#"<td class="unobs" title="not determined by the data: held at its start">{v:.digits$} unobservable</td>"#
                );
            }
            None => {
                let _ = write!(s, "<td>{v:.digits$}</td>");
            }
        }
    }
}

fn colour_cell(s: &mut String, c: Rgb, sigma: Option<[Option<f64>; 3]>) {
    let tip = match sigma {
        Some(u) if u.iter().any(Option::is_none) => " unobservable".to_string(),
        Some(u) => format!(
            " ± {} (of 255)",
            u.map(|v| number(v.map(|x| x * 255.0), 1)).join(", ")
        ),
        None => String::new(),
    };
    let class = if tip.contains("unobservable") {
        r#" class="l unobs""#
    } else {
        r#" class="l""#
    };
    let _ = write!(
        s,
        r#"<td{class}><span class="swatch" style="background:{h}"></span>{h}{tip}</td>"#,
        h = hex(c)
    );
}

fn control_point_row(s: &mut String, j: usize, p: &ControlPoint, fitted: &[FitField]) {
    let none = Uncertainty::default();
    let u = p.uncertainty.as_ref().unwrap_or(&none);
    let _ = write!(
        s,
        r#"<tr><td>{j}</td><td class="l">{:?}</td><td class="l">{:.4}, {:.4}, {:.4}</td>"#,
        p.texture, p.position[0], p.position[1], p.position[2]
    );
    triple_cells(s, &p.rotation, u.rotation.as_ref().map(|v| &v[..]), 2);
    triple_cells(s, &p.scale, u.scale.as_ref().map(|v| &v[..]), 4);
    colour_cell(s, p.colour1, u.colour1);
    colour_cell(s, p.colour2, u.colour2);
    if fitted.contains(&FitField::Offset) {
        triple_cells(s, &p.offset, u.offset.as_ref().map(|v| &v[..]), 4);
    }
    if fitted.contains(&FitField::Turbulence) {
        triple_cells(
            s,
            &[p.turbulence],
            u.turbulence.as_ref().map(std::slice::from_ref),
            4,
        );
    }
    s.push_str("</tr>");
}

/// Fields any point carries an uncertainty for, besides the four always shown.
fn extra_fields(points: &[ControlPoint]) -> Vec<FitField> {
    let mut out = Vec::new();
    if points
        .iter()
        .any(|p| p.uncertainty.as_ref().is_some_and(|u| u.offset.is_some()))
    {
        out.push(FitField::Offset);
    }
    if points.iter().any(|p| {
        p.uncertainty
            .as_ref()
            .is_some_and(|u| u.turbulence.is_some())
            || p.turbulence > 0.0
    }) {
        out.push(FitField::Turbulence);
    }
    out
}

fn photo_section(s: &mut String, v: &Verification, index: usize, view: &PhotoView) {
    let m = &v.metrics.photos[index];
    let disagrees = v
        .metrics
        .fit
        .as_ref()
        .and_then(|f| f.verdict.as_ref())
        .is_some_and(|verdict| verdict.photos.contains(&m.name));
    let _ = write!(
        s,
        "<h2 id=\"photo{index}\"{}>{}{}</h2>",
        if disagrees { r#" class="bad""# } else { "" },
        escape(&m.name),
        if disagrees {
            " — its strokes disagree with the fit"
        } else {
            ""
        }
    );
    s.push_str("<table><tr><th>ΔE mean</th><th>ΔE p95</th><th>PSNR dB</th><th>SSIM</th><th>object pixels</th><th>direction median °</th><th>p95 °</th><th>level median px</th><th>strokes</th><th>unexplained</th><th>render s</th></tr>");
    let _ = write!(
        s,
        "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{:.2}</td></tr></table>",
        number(m.colour.delta_e_mean, 2),
        number(m.colour.delta_e_p95, 2),
        number(m.colour.psnr_db, 2),
        number(m.colour.ssim, 4),
        m.colour.pixels,
        number(m.directions.median_deg, 2),
        number(m.directions.p95_deg, 2),
        number(m.level_px.median, 2),
        m.strokes,
        m.unexplained_strokes.len(),
        m.render_seconds
    );
    if let Some(a) = &m.alignment {
        let _ = write!(
            s,
            r#"<p{}>alignment with the photograph's mask: IoU {}, outlines {} px apart (median){}</p>"#,
            if a.disagrees { r#" class="bad""# } else { "" },
            number(a.iou, 3),
            number(a.boundary_offset_px, 1),
            if a.disagrees {
                " — pose, mesh or mask disagree"
            } else {
                ""
            }
        );
    }
    // The photograph with the strokes and the fitted directions over it, in photograph
    // pixels (the SVG's user units), whatever size the page draws it at.
    let (w, h) = (f64::from(m.width), f64::from(m.height));
    let _ = write!(
        s,
        r#"<div class="panels"><figure><svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {w} {h}" role="img"><image href="{}" x="0" y="0" width="{w}" height="{h}" preserveAspectRatio="none"/>"#,
        data_url("image/jpeg", &view.photograph_jpeg)
    );
    for (k, stroke) in view.strokes.iter().enumerate() {
        let unexplained = m.unexplained_strokes.contains(&k);
        let points: Vec<String> = stroke
            .iter()
            .map(|p| format!("{:.1},{:.1}", p.x, p.y))
            .collect();
        let _ = write!(
            s,
            r#"<polyline points="{}" fill="none" stroke="{}" stroke-width="2" vector-effect="non-scaling-stroke"{}><title>stroke {k}{}</title></polyline>"#,
            points.join(" "),
            if unexplained { "#ff2d2d" } else { "#ffd400" },
            if unexplained {
                r#" stroke-dasharray="6 4""#
            } else {
                ""
            },
            if unexplained {
                ": not explained by the set"
            } else {
                ""
            },
        );
    }
    let half =
        0.5 * 14.0 * (w.max(h) / f64::from(view.display_width.max(view.display_height))).max(1.0);
    for (p, d) in &view.fitted_directions {
        let (a, b) = (*p - *d * half, *p + *d * half);
        let _ = write!(
            s,
            r##"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="#00e5ff" stroke-width="1.5" vector-effect="non-scaling-stroke"/>"##,
            a.x, a.y, b.x, b.y
        );
    }
    let _ = write!(
        s,
        r#"</svg><figcaption>photograph: strokes (yellow; red dashed where the set does not explain them) and the set's vein direction (cyan)</figcaption></figure><figure><img alt="render" src="{}"><figcaption>render of the set, with the photographs' effects</figcaption></figure><figure><img alt="difference" src="{}"><figcaption>ΔE on the object (grey: not compared)</figcaption>{}</figure></div>"#,
        data_url("image/jpeg", &view.render_jpeg),
        data_url("image/jpeg", &view.difference_jpeg),
        difference_legend()
    );
    if let Some(jpeg) = &view.alignment_jpeg {
        let _ = write!(
            s,
            r#"<div class="panels"><figure><img alt="alignment" src="{}"><figcaption>alignment: the outline of the render's object (cyan) and of the photograph's mask (magenta)</figcaption></figure></div>"#,
            data_url("image/jpeg", jpeg)
        );
    }
    let _ = write!(
        s,
        r#"<div class="plots">{}</div>"#,
        histogram(
            &m.directions.histogram,
            &format!("direction residuals, {}", m.name),
            "degrees"
        )
    );
}

/// The ΔE colour bar under the difference maps.
fn difference_legend() -> String {
    let mut s = String::from(
        r#"<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 300 30" role="img"><title>ΔE scale</title>"#,
    );
    for i in 0..100 {
        let c = difference_colour(f64::from(i) * 0.2);
        let _ = write!(
            s,
            r#"<rect x="{}" y="0" width="3.1" height="14" fill="rgb({},{},{})"/>"#,
            i * 3,
            c[0],
            c[1],
            c[2]
        );
    }
    for v in [0.0, 2.3, 5.0, 10.0, 20.0] {
        let _ = write!(
            s,
            r#"<text x="{:.1}" y="26" font-size="9" text-anchor="middle">{v}</text>"#,
            (v * 15.0_f64).clamp(5.0, 290.0)
        );
    }
    s.push_str("</svg>");
    s
}

/// Whether the fit explains its data: a green line, or in red the reasons, the photographs
/// and the control points that disagree.
fn verdict_block(s: &mut String, verdict: &Verdict) {
    if verdict.explained {
        let _ = write!(
            s,
            r#"<p class="verdict good">The fit explains its data: {} of {} strokes unexplained.</p>"#,
            verdict.unexplained_strokes, verdict.strokes
        );
        return;
    }
    s.push_str(r#"<div class="verdict bad"><b>The fit does not explain its data.</b><ul>"#);
    for reason in &verdict.reasons {
        let _ = write!(s, "<li>{}</li>", escape(reason));
    }
    if !verdict.photos.is_empty() {
        let names: Vec<String> = verdict.photos.iter().map(|n| escape(n)).collect();
        let _ = write!(
            s,
            "<li>photographs that disagree: {}</li>",
            names.join(", ")
        );
    }
    if !verdict.control_points.is_empty() {
        let points: Vec<String> = verdict
            .control_points
            .iter()
            .map(|j| j.to_string())
            .collect();
        let _ = write!(
            s,
            "<li>control points that disagree: {}</li>",
            points.join(", ")
        );
    }
    s.push_str("</ul></div>");
}

/// The whole page.
pub fn html(v: &Verification) -> String {
    let m = &v.metrics;
    let mut s = String::with_capacity(1 << 20);
    let _ = write!(
        s,
        r##"<!DOCTYPE html><html lang="en"><head><meta charset="utf-8"><meta name="viewport" content="width=device-width, initial-scale=1"><title>tcf verification: {d}</title><style>{STYLE}</style></head><body><h1>tcf verification</h1><p class="sub">dataset {d} · control set {c}</p><p class="legend"><a href="#summary">summary</a> <a href="#points">control points</a> <a href="#photos">photographs</a> <a href="#fit">fit</a> <a href="#timings">timings</a></p>"##,
        d = escape(&m.dataset),
        c = escape(&m.controls)
    );

    s.push_str(r#"<h2 id="summary">Summary</h2>"#);
    if let Some(verdict) = m.fit.as_ref().and_then(|f| f.verdict.as_ref()) {
        verdict_block(&mut s, verdict);
    }
    s.push_str(r#"<div class="cards">"#);
    let o = &m.overall;
    card(
        &mut s,
        &number(o.colour.delta_e_mean, 2),
        "mean ΔE on the object",
        "",
    );
    card(
        &mut s,
        &number(o.colour.delta_e_p95, 2),
        "95th percentile ΔE",
        "",
    );
    card(&mut s, &number(o.colour.psnr_db, 2), "PSNR, dB", "");
    card(&mut s, &number(o.colour.ssim, 4), "SSIM", "");
    card(
        &mut s,
        &format!("{}°", number(o.directions.median_deg, 2)),
        &format!(
            "median direction residual ({} samples)",
            o.directions.samples
        ),
        "",
    );
    card(
        &mut s,
        &format!("{}°", number(o.directions.p95_deg, 2)),
        "95th percentile direction residual",
        "",
    );
    card(
        &mut s,
        &format!("{} / {}", o.unexplained_strokes, o.strokes),
        "strokes the set does not explain",
        if o.unexplained_strokes > 0 {
            "bad"
        } else {
            "good"
        },
    );
    card(
        &mut s,
        &m.unobservable.len().to_string(),
        "unobservable parameters",
        if m.unobservable.is_empty() {
            "good"
        } else {
            "bad"
        },
    );
    if let Some(f) = &m.fit {
        card(
            &mut s,
            if f.converged {
                "converged"
            } else {
                "not converged"
            },
            &format!(
                "fit, {:.2} s{}",
                f.seconds,
                f.termination
                    .map(|t| format!(" ({t:?})"))
                    .unwrap_or_default()
            ),
            if f.converged { "good" } else { "bad" },
        );
    }
    if let Some(a) = &o.alignment {
        card(
            &mut s,
            &number(a.median_iou, 3),
            &format!(
                "median IoU of the renders' objects with the {} photographs' masks \
                 (smallest {}; outlines {} px apart, median)",
                a.photographs,
                number(a.min_iou, 3),
                number(a.median_boundary_offset_px, 1)
            ),
            if a.disagreeing.is_empty() {
                "good"
            } else {
                "bad"
            },
        );
    }
    if let Some(t) = &m.against_truth {
        card(
            &mut s,
            &format!("{}°", number(t.median_axis_deg, 2)),
            "median vein-axis error against the truth",
            "",
        );
        card(
            &mut s,
            &format!(
                "{} %",
                number(t.median_abs_scale_error.map(|e| e * 100.0), 2)
            ),
            "median scale error against the truth",
            "",
        );
    }
    s.push_str("</div>");
    if let Some(a) = o.alignment.as_ref().filter(|a| !a.disagreeing.is_empty()) {
        let names: Vec<String> = a.disagreeing.iter().map(|n| escape(n)).collect();
        let _ = write!(
            s,
            r#"<p class="verdict bad">Pose, mesh or mask disagree (IoU below {}) on: {}. Check these photographs' poses, the mesh's frame and units, and their masks before reading their colours.</p>"#,
            a.min_iou_expected,
            names.join(", ")
        );
    }
    let _ = write!(
        s,
        r#"<div class="plots">{}</div>"#,
        histogram(
            &o.directions.histogram,
            "direction residuals, every photograph",
            "degrees"
        )
    );

    s.push_str("<h2 id=\"points\">Control points</h2><p>Values with one standard deviation where they were fitted. Cells marked <span style=\"background:#fff3cd\">unobservable</span> were not determined by the strokes and photographs and are held at their start: add strokes or photographs near that point, or remove it.</p>");
    let points = &m.control_set.control_points;
    let extra = extra_fields(points);
    s.push_str(r#"<table><tr><th>#</th><th class="l">texture</th><th class="l">position</th><th>rx °</th><th>ry °</th><th>rz °</th><th>sx</th><th>sy</th><th>sz</th><th class="l">colour1</th><th class="l">colour2</th>"#);
    if extra.contains(&FitField::Offset) {
        s.push_str("<th>tx</th><th>ty</th><th>tz</th>");
    }
    if extra.contains(&FitField::Turbulence) {
        s.push_str("<th>turbulence</th>");
    }
    s.push_str("</tr>");
    for (j, p) in points.iter().enumerate() {
        control_point_row(&mut s, j, p, &extra);
    }
    let _ = write!(
        s,
        "</table><p>order {} · radius {}</p>",
        m.control_set.order, m.control_set.radius
    );
    if let Some(t) = &m.against_truth {
        s.push_str(r#"<h3>Against the truth</h3><table><tr><th>#</th><th>vein axis °</th><th>scale error %</th><th>ΔE colour1</th><th>ΔE colour2</th></tr>"#);
        for e in &t.points {
            let _ = write!(
                s,
                "<tr><td>{}</td><td>{}</td><td>{:+.2}</td><td>{:.2}</td><td>{:.2}</td></tr>",
                e.control_point,
                number(e.axis_deg, 2),
                e.scale_error * 100.0,
                e.colour1_delta_e,
                e.colour2_delta_e
            );
        }
        let _ = write!(
            s,
            "<tr><th>median</th><th>{}</th><th>{}</th><th>{}</th><th>{}</th></tr></table>",
            number(t.median_axis_deg, 2),
            number(t.median_abs_scale_error.map(|e| e * 100.0), 2),
            number(t.median_colour1_delta_e, 2),
            number(t.median_colour2_delta_e, 2)
        );
    }

    s.push_str(r#"<h2 id="photos">Photographs</h2><p class="legend">"#);
    for (i, p) in m.photos.iter().enumerate() {
        let _ = write!(
            s,
            r##"<span><a href="#photo{i}">{}</a></span>"##,
            escape(&p.name)
        );
    }
    s.push_str("</p>");
    for (i, view) in v.views.iter().enumerate() {
        photo_section(&mut s, v, i, view);
    }

    if let Some(f) = &m.fit {
        s.push_str(r#"<h2 id="fit">Fit</h2>"#);
        let series: Vec<Series> = f
            .stages
            .iter()
            .filter(|st| !st.cost_history.is_empty())
            .map(|st| Series {
                name: &st.name,
                costs: &st.cost_history,
            })
            .collect();
        let _ = write!(
            s,
            r#"<div class="plots">{}</div>"#,
            cost_plot(&series, "cost per iteration and stage")
        );
        s.push_str(r#"<table><tr><th class="l">stage</th><th>parameters</th><th>residuals</th><th>iterations</th><th>start cost</th><th>end cost</th><th class="l">stopped by</th><th>seconds</th></tr>"#);
        for st in &f.stages {
            let _ = write!(
                s,
                r#"<tr><td class="l">{}</td><td>{}</td><td>{}</td><td>{}</td><td>{:.4e}</td><td>{:.4e}</td><td class="l">{}</td><td>{:.3}</td></tr>"#,
                escape(&st.name),
                st.parameters,
                st.residuals,
                st.iterations,
                st.start_cost,
                st.end_cost,
                st.termination
                    .map(|t| format!("{t:?}"))
                    .unwrap_or_else(|| "closed form".into()),
                st.seconds
            );
        }
        s.push_str("</table>");
    }

    let t = &m.timings;
    let _ = write!(
        s,
        r#"<h2 id="timings">Timings</h2><table><tr><th class="l">step</th><th>seconds</th></tr>{}<tr><td class="l">rendering</td><td>{:.2}</td></tr><tr><td class="l">measuring the strokes</td><td>{:.2}</td></tr><tr><td class="l">verification in all</td><td>{:.2}</td></tr></table></body></html>"#,
        m.fit
            .as_ref()
            .map(|f| format!(
                r#"<tr><td class="l">fit</td><td>{:.2}</td></tr>"#,
                f.seconds
            ))
            .unwrap_or_default(),
        t.render_seconds,
        t.strokes_seconds,
        t.total_seconds
    );
    s.push('\n');
    s
}
