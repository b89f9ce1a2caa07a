//! The report's plots as inline SVG: a histogram and the cost of a fit per iteration. Each
//! is drawn in its own 480 × 240 user-unit box and scales with the page.

use std::fmt::Write;

use serde::{Deserialize, Serialize};

/// Plot box in SVG user units, and its margins (left, right, top, bottom).
const WIDTH: f64 = 480.0;
const HEIGHT: f64 = 240.0;
const MARGIN: [f64; 4] = [56.0, 12.0, 36.0, 40.0];

/// Colours of successive series (a colour-blind-safe palette, Okabe & Ito).
const SERIES: [&str; 7] = [
    "#0072b2", "#e69f00", "#009e73", "#cc79a7", "#56b4e9", "#d55e00", "#000000",
];

/// Escapes text for HTML and SVG.
pub fn escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Counts of values in bins: bin i holds `edges[i] ≤ v < edges[i + 1]` (the last bin
/// includes its upper edge and everything above).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Histogram {
    /// Bin edges, ascending.
    pub edges: Vec<f64>,
    /// Values per bin.
    pub counts: Vec<usize>,
}

impl Histogram {
    /// Bins the finite values of `values` at `edges` (at least two, ascending).
    pub fn of(values: impl Iterator<Item = f64>, edges: &[f64]) -> Self {
        let bins = edges.len().saturating_sub(1);
        let mut counts = vec![0; bins];
        for v in values.filter(|v| v.is_finite()) {
            if bins == 0 || v < edges[0] {
                continue;
            }
            let i = edges.partition_point(|e| *e <= v).saturating_sub(1);
            counts[i.min(bins - 1)] += 1;
        }
        Self {
            edges: edges.to_vec(),
            counts,
        }
    }
}

fn open(title: &str) -> String {
    format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {WIDTH} {HEIGHT}" class="plot" role="img"><title>{t}</title><rect width="{WIDTH}" height="{HEIGHT}" fill="white"/><text x="{x}" y="16" font-size="13" text-anchor="middle">{t}</text>"#,
        t = escape(title),
        x = WIDTH / 2.0,
    )
}

/// A bar chart of `histogram`, bins equally wide whatever their edges, labelled by them.
pub fn histogram(histogram: &Histogram, title: &str, unit: &str) -> String {
    let mut s = open(title);
    let [left, right, top, bottom] = MARGIN;
    let (w, h) = (WIDTH - left - right, HEIGHT - top - bottom);
    let bins = histogram.counts.len().max(1);
    let most = histogram.counts.iter().copied().max().unwrap_or(0).max(1) as f64;
    let bar = w / bins as f64;
    for (i, &count) in histogram.counts.iter().enumerate() {
        let height = h * count as f64 / most;
        let _ = write!(
            s,
            r##"<rect x="{:.1}" y="{:.1}" width="{:.1}" height="{:.1}" fill="#0072b2"><title>{}–{} {}: {}</title></rect>"##,
            left + bar * i as f64 + 1.0,
            top + h - height,
            (bar - 2.0).max(0.5),
            height,
            histogram.edges[i],
            histogram.edges[i + 1],
            escape(unit),
            count
        );
        if count > 0 {
            let _ = write!(
                s,
                r#"<text x="{:.1}" y="{:.1}" font-size="10" text-anchor="middle">{count}</text>"#,
                left + bar * (i as f64 + 0.5),
                top + h - height - 3.0
            );
        }
    }
    for (i, edge) in histogram.edges.iter().enumerate() {
        let _ = write!(
            s,
            r#"<text x="{:.1}" y="{:.1}" font-size="10" text-anchor="middle">{edge}</text>"#,
            left + bar * i as f64,
            top + h + 14.0
        );
    }
    let _ = write!(
        s,
        r##"<line x1="{left}" y1="{y}" x2="{x2}" y2="{y}" stroke="#333"/><text x="{cx}" y="{ly}" font-size="11" text-anchor="middle">{unit}</text><text x="14" y="{my}" font-size="11" text-anchor="middle" transform="rotate(-90 14 {my})">samples</text></svg>"##,
        y = top + h,
        x2 = left + w,
        cx = left + w / 2.0,
        ly = HEIGHT - 6.0,
        my = top + h / 2.0,
        unit = escape(unit)
    );
    s
}

/// One series of a cost plot: a name and its costs, the first at iteration 0.
pub struct Series<'a> {
    /// Legend text.
    pub name: &'a str,
    /// Cost after each iteration, the start first.
    pub costs: &'a [f64],
}

/// The costs of successive stages against the running iteration count, on a log axis
/// (each stage continues where the last ended; non-positive costs are left out).
pub fn cost_plot(series: &[Series], title: &str) -> String {
    let mut s = open(title);
    let [left, right, top, bottom] = MARGIN;
    let (w, h) = (WIDTH - left - right, HEIGHT - top - bottom);
    let positive = || {
        series
            .iter()
            .flat_map(|p| p.costs.iter().copied())
            .filter(|c| *c > 0.0 && c.is_finite())
    };
    let total: usize = series.iter().map(|p| p.costs.len().saturating_sub(1)).sum();
    let (Some(lo), Some(hi)) = (positive().reduce(f64::min), positive().reduce(f64::max)) else {
        s.push_str(r#"<text x="240" y="120" font-size="12" text-anchor="middle">no iterative stage</text></svg>"#);
        return s;
    };
    let (l0, l1) = (
        lo.log10().floor(),
        hi.log10().ceil().max(lo.log10().floor() + 1.0),
    );
    let x_of = |i: usize| left + w * i as f64 / total.max(1) as f64;
    let y_of = |c: f64| top + h * (l1 - c.log10()) / (l1 - l0);
    let decades = (l1 - l0) as i32;
    let step = (decades / 6).max(1);
    for d in (0..=decades).step_by(step as usize) {
        let e = l0 + f64::from(d);
        let y = y_of(10f64.powf(e));
        let _ = write!(
            s,
            r##"<line x1="{left}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#ddd"/><text x="{:.1}" y="{:.1}" font-size="10" text-anchor="end">1e{e}</text>"##,
            left + w,
            left - 4.0,
            y + 3.0
        );
    }
    let mut start = 0;
    for (k, p) in series.iter().enumerate() {
        let colour = SERIES[k % SERIES.len()];
        let points: Vec<String> = p
            .costs
            .iter()
            .enumerate()
            .filter(|(_, c)| **c > 0.0 && c.is_finite())
            .map(|(i, c)| format!("{:.1},{:.1}", x_of(start + i), y_of(*c)))
            .collect();
        let _ = write!(
            s,
            r#"<polyline points="{}" fill="none" stroke="{colour}" stroke-width="1.5"><title>{}</title></polyline>"#,
            points.join(" "),
            escape(p.name)
        );
        let _ = write!(
            s,
            r#"<rect x="{:.1}" y="{:.1}" width="10" height="3" fill="{colour}"/><text x="{:.1}" y="{:.1}" font-size="10">{}</text>"#,
            left + w - 110.0,
            top + 8.0 + 13.0 * k as f64,
            left + w - 96.0,
            top + 12.0 + 13.0 * k as f64,
            escape(p.name)
        );
        start += p.costs.len().saturating_sub(1);
    }
    let _ = write!(
        s,
        r##"<line x1="{left}" y1="{y}" x2="{x2}" y2="{y}" stroke="#333"/><text x="{left}" y="{ty}" font-size="10" text-anchor="middle">0</text><text x="{x2}" y="{ty}" font-size="10" text-anchor="middle">{total}</text><text x="{cx}" y="{ly}" font-size="11" text-anchor="middle">iteration (all stages)</text><text x="14" y="{my}" font-size="11" text-anchor="middle" transform="rotate(-90 14 {my})">cost</text></svg>"##,
        y = top + h,
        x2 = left + w,
        ty = top + h + 14.0,
        cx = left + w / 2.0,
        ly = HEIGHT - 6.0,
        my = top + h / 2.0,
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_bins_at_their_edges() {
        let h = Histogram::of(
            [0.0, 0.5, 1.0, 1.5, 2.0, 7.0, f64::NAN, -1.0].into_iter(),
            &[0.0, 1.0, 2.0, 4.0],
        );
        assert_eq!(h.counts, vec![2, 2, 2]);
        let svg = histogram(&h, "a < b", "deg");
        assert!(svg.starts_with("<svg") && svg.ends_with("</svg>"));
        assert!(svg.contains("a &lt; b") && svg.matches("<rect").count() == 4);
    }

    #[test]
    fn cost_plots_skip_non_positive_costs_and_say_when_empty() {
        let a = [10.0, 1.0, 0.1];
        let b = [0.1, 0.0, 0.05];
        let svg = cost_plot(
            &[
                Series {
                    name: "directions",
                    costs: &a,
                },
                Series {
                    name: "crests",
                    costs: &b,
                },
            ],
            "cost",
        );
        assert_eq!(svg.matches("<polyline").count(), 2);
        assert!(!svg.contains("NaN") && !svg.contains("inf"));
        let empty = cost_plot(&[], "cost");
        assert!(empty.contains("no iterative stage"));
    }
}
