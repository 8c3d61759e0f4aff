//! A tiny line-plot writer: one SVG document with axes, ticks, grid, labels,
//! an optional log-scaled y axis, marked vertical lines and a legend.

use std::fmt::Write;

const W: f64 = 840.0;
const H: f64 = 470.0;
const LEFT: f64 = 84.0;
const RIGHT: f64 = W - 200.0;
const TOP: f64 = 64.0;
const BOTTOM: f64 = H - 58.0;
/// Points per drawn line beyond which a line is thinned (every k-th point).
const MAX_POINTS: usize = 4000;
const COLORS: [&str; 10] = [
    "#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf",
    "#bcbd22", "#7f7f7f",
];

/// One line of a plot.
#[derive(Debug, Clone, Default)]
pub struct Series {
    pub label: String,
    /// (x, y) points; non-finite points (and y <= 0 on a log axis) break the line.
    pub points: Vec<[f64; 2]>,
    pub dashed: bool,
    /// A fixed colour (`#rrggbb`); by default the next of a palette.
    pub color: Option<&'static str>,
}

/// A plot: lines over shared axes.
#[derive(Debug, Clone, Default)]
pub struct Plot {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub log_y: bool,
    /// Fixed x range; by default the data's, rounded out to ticks.
    pub x_range: Option<(f64, f64)>,
    pub series: Vec<Series>,
    /// Dotted vertical lines with a label at the top (e.g. stage starts).
    pub marks: Vec<(f64, String)>,
    /// Text shown in the middle of an empty plot.
    pub empty_note: String,
}

/// Escapes text for SVG content and attribute values.
pub fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn nice_step(span: f64, target: f64) -> f64 {
    let raw = span / target;
    let mag = 10f64.powf(raw.log10().floor());
    let f = raw / mag;
    mag * [1.0, 2.0, 2.5, 5.0, 10.0]
        .into_iter()
        .find(|&m| f <= m * 1.0001)
        .unwrap_or(10.0)
}

/// Range and ticks of a linear axis over `[min, max]`.
fn linear_axis(min: f64, max: f64) -> (f64, f64, Vec<f64>) {
    let (mut min, mut max) = if min.is_finite() && max.is_finite() {
        (min, max)
    } else {
        (0.0, 1.0)
    };
    if max - min <= 1e-12 * max.abs().max(min.abs()) {
        let pad = if max == 0.0 { 1.0 } else { 0.05 * max.abs() };
        (min, max) = (min - pad, max + pad);
    }
    let step = nice_step(max - min, 6.0);
    let lo = (min / step + 1e-9).floor() * step;
    let hi = (max / step - 1e-9).ceil() * step;
    let n = ((hi - lo) / step).round() as usize;
    let ticks = (0..=n)
        .map(|i| lo + i as f64 * step)
        .map(|t| if t.abs() < step * 1e-9 { 0.0 } else { t })
        .collect();
    (lo, hi, ticks)
}

/// A tick label with as many decimals as the step needs.
fn tick_label(v: f64, step: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    if v.abs() >= 1e6 || step < 1e-4 {
        return format!("{v:.2e}");
    }
    let decimals = (0..8).find(|&d| {
        let s = step * 10f64.powi(d);
        (s - s.round()).abs() < 1e-6 * s.max(1.0)
    });
    format!("{v:.*}", decimals.unwrap_or(8) as usize)
}

/// Renders `plot` as a standalone SVG document.
pub fn render(plot: &Plot) -> String {
    let valid = |p: &[f64; 2]| p[0].is_finite() && p[1].is_finite() && (!plot.log_y || p[1] > 0.0);
    let all = || {
        plot.series
            .iter()
            .flat_map(|s| s.points.iter())
            .filter(|p| valid(p))
    };
    let fold = |f: fn(f64, f64) -> f64, init: f64, k: usize| all().map(|p| p[k]).fold(init, f);
    let (xlo, xhi, xticks) = match plot.x_range {
        Some((lo, hi)) if lo.is_finite() && hi.is_finite() && hi > lo => {
            let step = nice_step(hi - lo, 6.0);
            let first = (lo / step - 1e-9).ceil() as i64;
            let last = (hi / step + 1e-9).floor() as i64;
            (lo, hi, (first..=last).map(|k| k as f64 * step).collect())
        }
        _ => linear_axis(
            fold(f64::min, f64::INFINITY, 0),
            fold(f64::max, f64::NEG_INFINITY, 0),
        ),
    };
    let (y_min, y_max) = (
        fold(f64::min, f64::INFINITY, 1),
        fold(f64::max, f64::NEG_INFINITY, 1),
    );
    // y in axis units: log10(y) on a log axis.
    let (ylo, yhi, yticks): (f64, f64, Vec<f64>) = if plot.log_y {
        let (a, b) = if y_min.is_finite() {
            (y_min.log10().floor(), y_max.log10().ceil())
        } else {
            (-3.0, 0.0)
        };
        let b = if b <= a { a + 1.0 } else { b };
        (a, b, (a as i64..=b as i64).map(|d| d as f64).collect())
    } else {
        linear_axis(y_min, y_max)
    };
    let px = |x: f64| LEFT + (x - xlo) / (xhi - xlo) * (RIGHT - LEFT);
    let py = |y: f64| {
        let y = if plot.log_y { y.log10() } else { y };
        BOTTOM - (y - ylo) / (yhi - ylo) * (BOTTOM - TOP)
    };
    let py_axis = |t: f64| BOTTOM - (t - ylo) / (yhi - ylo) * (BOTTOM - TOP);

    let mut s = String::new();
    let _ = write!(
        s,
        r##"<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" viewBox="0 0 {W} {H}" font-family="DejaVu Sans, Helvetica, Arial, sans-serif" font-size="12">
<rect width="100%" height="100%" fill="white"/>
<defs><clipPath id="area"><rect x="{}" y="{}" width="{}" height="{}"/></clipPath></defs>
<text x="{}" y="24" text-anchor="middle" font-size="15" font-weight="bold">{}</text>
"##,
        // A little beyond the frame, so that markers on its edge stay whole.
        LEFT - 4.0,
        TOP - 4.0,
        RIGHT - LEFT + 8.0,
        BOTTOM - TOP + 8.0,
        (LEFT + RIGHT) / 2.0,
        escape(&plot.title)
    );
    // Grid and ticks.
    let x_step = xticks.get(1).map_or(1.0, |t| t - xticks[0]);
    for &t in &xticks {
        let x = px(t);
        let _ = writeln!(
            s,
            r##"<line x1="{x:.2}" y1="{TOP}" x2="{x:.2}" y2="{BOTTOM}" stroke="#e4e4e4"/><line x1="{x:.2}" y1="{BOTTOM}" x2="{x:.2}" y2="{}" stroke="black"/><text x="{x:.2}" y="{}" text-anchor="middle">{}</text>"##,
            BOTTOM + 5.0,
            BOTTOM + 19.0,
            tick_label(t, x_step)
        );
    }
    let y_step = yticks.get(1).map_or(1.0, |t| t - yticks[0]);
    let label_every = ((yticks.len() as f64 - 1.0) / 8.0).ceil().max(1.0) as usize;
    for (i, &t) in yticks.iter().enumerate() {
        let y = py_axis(t);
        let _ = writeln!(
            s,
            r##"<line x1="{LEFT}" y1="{y:.2}" x2="{RIGHT}" y2="{y:.2}" stroke="#e4e4e4"/><line x1="{}" y1="{y:.2}" x2="{LEFT}" y2="{y:.2}" stroke="black"/>"##,
            LEFT - 5.0
        );
        let label = if !plot.log_y {
            tick_label(t, y_step)
        } else if i % label_every == 0 {
            format!(r#"10<tspan dy="-6" font-size="9">{}</tspan>"#, t as i64)
        } else {
            continue;
        };
        let _ = writeln!(
            s,
            r#"<text x="{}" y="{:.2}" text-anchor="end">{label}</text>"#,
            LEFT - 8.0,
            y + 4.0
        );
    }
    if plot.log_y && yticks.len() <= 7 {
        for d in yticks.iter().take(yticks.len() - 1) {
            for m in 2..10 {
                let y = py_axis(d + (m as f64).log10());
                let _ = writeln!(
                    s,
                    r##"<line x1="{}" y1="{y:.2}" x2="{LEFT}" y2="{y:.2}" stroke="black"/>"##,
                    LEFT - 3.0
                );
            }
        }
    }
    let _ = writeln!(
        s,
        r#"<rect x="{LEFT}" y="{TOP}" width="{}" height="{}" fill="none" stroke="black"/>
<text x="{}" y="{}" text-anchor="middle">{}</text>
<text transform="translate(22 {}) rotate(-90)" text-anchor="middle">{}</text>"#,
        RIGHT - LEFT,
        BOTTOM - TOP,
        (LEFT + RIGHT) / 2.0,
        H - 16.0,
        escape(&plot.x_label),
        (TOP + BOTTOM) / 2.0,
        escape(&plot.y_label)
    );
    // Mark labels go above the frame, in the first of two rows where they
    // do not collide.
    let mut row_end: Vec<f64> = vec![f64::NEG_INFINITY; 2];
    for (x, label) in &plot.marks {
        if x.is_finite() && *x >= xlo && *x <= xhi {
            let x = px(*x);
            let width = 6.0 * label.chars().count() as f64;
            let mut tx = (x + 3.0).min(RIGHT - width - 2.0);
            // No free row: the emptier one, the label pushed right past its neighbour.
            let row = (0..row_end.len())
                .find(|&r| row_end[r] < tx)
                .unwrap_or_else(|| {
                    let r = (row_end[1] < row_end[0]) as usize;
                    tx = row_end[r];
                    r
                });
            row_end[row] = tx + width + 4.0;
            let _ = writeln!(
                s,
                r##"<line x1="{x:.2}" y1="{}" x2="{x:.2}" y2="{BOTTOM}" stroke="#555" stroke-dasharray="2 3"/><text x="{tx:.2}" y="{}" font-size="10" fill="#555">{}</text>"##,
                TOP - 16.0 - 12.0 * row as f64,
                TOP - 6.0 - 12.0 * row as f64,
                escape(label)
            );
        }
    }
    if all().next().is_none() && !plot.empty_note.is_empty() {
        let _ = writeln!(
            s,
            r##"<text x="{}" y="{}" text-anchor="middle" fill="#555">{}</text>"##,
            (LEFT + RIGHT) / 2.0,
            (TOP + BOTTOM) / 2.0,
            escape(&plot.empty_note)
        );
    }

    // Lines, clipped to the plot area, then the legend.
    s.push_str("<g clip-path=\"url(#area)\" fill=\"none\" stroke-width=\"1.6\" stroke-linejoin=\"round\">\n");
    let mut legend = String::new();
    let mut palette = COLORS.iter().cycle();
    for (i, series) in plot.series.iter().enumerate() {
        let color = series.color.unwrap_or_else(|| palette.next().unwrap());
        let dash = if series.dashed {
            r#" stroke-dasharray="6 4""#
        } else {
            ""
        };
        let count = series.points.iter().filter(|p| valid(p)).count();
        let markers = count <= 40 && !series.dashed;
        for segment in series.points.split(|p| !valid(p)).filter(|g| !g.is_empty()) {
            let stride = segment.len().div_ceil(MAX_POINTS);
            let mut pts: Vec<&[f64; 2]> = segment.iter().step_by(stride).collect();
            if stride > 1 {
                pts.push(segment.last().unwrap());
            }
            if pts.len() > 1 {
                let _ = write!(s, r#"<polyline stroke="{color}"{dash} points=""#);
                for p in &pts {
                    let _ = write!(s, "{:.2},{:.2} ", px(p[0]), py(p[1]));
                }
                s.push_str("\"/>\n");
            }
            if markers || pts.len() == 1 {
                for p in &pts {
                    let _ = writeln!(
                        s,
                        r#"<circle cx="{:.2}" cy="{:.2}" r="2.8" fill="{color}" stroke="none"/>"#,
                        px(p[0]),
                        py(p[1])
                    );
                }
            }
        }
        let y = TOP + 8.0 + 20.0 * i as f64;
        let x = RIGHT + 14.0;
        let mut label: String = series.label.chars().take(24).collect();
        if count == 0 {
            label.push_str(" (no data)");
        }
        let _ = writeln!(
            legend,
            r#"<line x1="{x}" y1="{y}" x2="{}" y2="{y}" stroke="{color}" stroke-width="2"{dash}/>"#,
            x + 26.0
        );
        if markers {
            let _ = writeln!(
                legend,
                r#"<circle cx="{}" cy="{y}" r="2.8" fill="{color}"/>"#,
                x + 13.0
            );
        }
        let _ = writeln!(
            legend,
            r#"<text x="{}" y="{}" class="legend">{}</text>"#,
            x + 32.0,
            y + 4.0,
            escape(&label)
        );
    }
    s.push_str("</g>\n");
    s.push_str(&legend);
    s.push_str("</svg>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_data() {
        let (lo, hi, t) = linear_axis(0.0, 7.3);
        assert_eq!((lo, hi), (0.0, 8.0));
        assert_eq!(t, vec![0.0, 2.0, 4.0, 6.0, 8.0]);
        let (lo, hi, _) = linear_axis(0.5512, 0.6431);
        assert!(lo <= 0.5512 && hi >= 0.6431 && hi - lo < 0.2);
        assert!(linear_axis(3.0, 3.0).2.len() > 1);
        assert_eq!(tick_label(0.25, 0.25), "0.25");
        assert_eq!(tick_label(4.0, 2.0), "4");
        assert_eq!(tick_label(0.6, 0.02), "0.60");
    }

    #[test]
    fn renders_lines_gaps_and_escapes() {
        let plot = Plot {
            title: "a < b & c".into(),
            log_y: true,
            series: vec![
                Series {
                    label: "one".into(),
                    points: vec![[0.0, 1e-3], [1.0, 0.0], [2.0, 1e-6], [3.0, 1e-9]],
                    ..Default::default()
                },
                Series {
                    label: "empty".into(),
                    ..Default::default()
                },
            ],
            ..Default::default()
        };
        let svg = render(&plot);
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert!(svg.contains("a &lt; b &amp; c"));
        // The zero breaks the line: one lone point, one two-point line.
        assert_eq!(svg.matches("<polyline").count(), 1);
        assert!(svg.contains("empty (no data)"));
        assert!(svg.contains(">-9</tspan>") && svg.contains(">-3</tspan>"));
    }
}
