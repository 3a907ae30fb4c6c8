//! Minimal SVG plots (no dependencies): one panel, several labelled series drawn as sampled
//! lines, as zero-order-hold steps or as unjoined markers (a scatter plot), axis labels with units, labelled horizontal levels
//! (set-points and limits).
use std::fmt::Write;

/// How a series joins its samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Draw {
    /// Straight segments between samples: a sampled continuous signal (an output).
    #[default]
    Line,
    /// Zero-order hold: y\[k\] holds from x\[k\] to x\[k+1\], a vertical jump at x\[k+1\]; a
    /// piecewise-constant input. With one more x than y, the last value holds until the last x
    /// (the end of its interval); with as many, the last value is a point at its x.
    Step,
    /// One circle per sample, nothing joining them: a scatter plot (one marker per run of a
    /// sweep). Non-finite samples are not drawn.
    Marker,
}

pub struct Series {
    pub label: String,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub draw: Draw,
}

/// What a horizontal level marks; it sets the line style and where its label sits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LevelKind {
    /// A set-point or target (dashed, label at the right end).
    Target,
    /// A bound (dotted red, label at the left end).
    Limit,
}

/// A labelled horizontal line, drawn as "`label` = `value`" (e.g. "y_s = 5526").
pub struct Level {
    pub label: String,
    pub value: f64,
    pub kind: LevelKind,
}

impl Level {
    pub fn target(label: impl Into<String>, value: f64) -> Self {
        Level {
            label: label.into(),
            value,
            kind: LevelKind::Target,
        }
    }
    pub fn limit(label: impl Into<String>, value: f64) -> Self {
        Level {
            label: label.into(),
            value,
            kind: LevelKind::Limit,
        }
    }
    /// The text written beside the line: the label and the value to 4 significant digits
    /// ([`fmt_compact`]).
    pub fn text(&self) -> String {
        format!("{} = {}", self.label, fmt_compact(self.value, 4))
    }
}

pub struct Plot {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    /// Horizontal set-points and limits.
    pub references: Vec<Level>,
}

/// The SVG path data of one series in pixel coordinates (`px`, `py` map data to pixels).
/// [`Draw::Line`]: `M x0,y0 L x1,y1 ...`; [`Draw::Step`]: `M x0,y0 H x1 V y1 H x2 ...`, each
/// value held over its interval; [`Draw::Marker`]: empty (the markers are circles, see
/// [`Plot::to_svg`]). A non-finite sample breaks the path (the next finite one
/// starts a new `M`).
pub fn series_path(ser: &Series, px: impl Fn(f64) -> f64, py: impl Fn(f64) -> f64) -> String {
    let mut d = String::new();
    let mut open = false;
    match ser.draw {
        Draw::Line => {
            for (x, y) in ser.x.iter().zip(&ser.y) {
                if !(x.is_finite() && y.is_finite()) {
                    open = false;
                    continue;
                }
                let _ = write!(
                    d,
                    "{}{}{:.2},{:.2}",
                    if d.is_empty() { "" } else { " " },
                    if open { "L" } else { "M" },
                    px(*x),
                    py(*y)
                );
                open = true;
            }
        }
        Draw::Marker => {}
        Draw::Step => {
            for (k, y) in ser.y.iter().enumerate() {
                let Some(&x) = ser.x.get(k) else { break };
                if !(x.is_finite() && y.is_finite()) {
                    open = false;
                    continue;
                }
                let sep = if d.is_empty() { "" } else { " " };
                if open {
                    let _ = write!(d, " V{:.2}", py(*y));
                } else {
                    let _ = write!(d, "{sep}M{:.2},{:.2}", px(x), py(*y));
                    open = true;
                }
                match ser.x.get(k + 1) {
                    Some(x1) if x1.is_finite() => {
                        let _ = write!(d, " H{:.2}", px(*x1));
                    }
                    _ => open = false,
                }
            }
        }
    }
    d
}

const COLORS: [&str; 8] = [
    "#000000", "#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2",
];

fn nice_ticks(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    let span = (hi - lo).max(1e-300);
    let raw = span / n as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| span / s <= n as f64)
        .unwrap_or(10.0 * mag);
    let start = (lo / step).ceil() * step;
    let mut t = vec![];
    let mut v = start;
    while v <= hi + 1e-9 * span {
        t.push(v);
        v += step;
    }
    t
}

/// `v` to `sig` significant digits without trailing zeros; exponent form outside [1e-3, 1e5):
/// 5526.0012 -> "5526", -0.86237 -> "-0.8624", 1e300 -> "1e300".
pub fn fmt_compact(v: f64, sig: usize) -> String {
    if v == 0.0 || !v.is_finite() {
        return if v == 0.0 { "0".into() } else { v.to_string() };
    }
    let sig = sig.max(1);
    let e = v.abs().log10().floor() as i32;
    let trim = |s: String| {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    };
    if !(-3..5).contains(&e) {
        let m = format!("{:.*e}", sig - 1, v);
        match m.split_once('e') {
            Some((mant, exp)) => format!("{}e{exp}", trim(mant.to_string())),
            None => m,
        }
    } else {
        let decimals = (sig as i32 - 1 - e).max(0) as usize;
        trim(format!("{v:.decimals$}"))
    }
}

/// Compact number for ticks and labels: up to 4 decimals without trailing zeros, or 3
/// significant digits in exponent form outside [1e-3, 1e5).
pub fn fmt_tick(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.abs() >= 1e5 || v.abs() < 1e-3 {
        format!("{v:.2e}")
    } else {
        let s = format!("{v:.4}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

impl Plot {
    pub fn to_svg(&self) -> String {
        let (w, h) = (900.0, 500.0);
        let (l, r, t, b) = (90.0, 200.0, 40.0, 60.0);
        let finite = |v: &f64| v.is_finite();
        let xs = self
            .series
            .iter()
            .flat_map(|s| s.x.iter().copied())
            .filter(finite);
        let (xmin, xmax) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
        let ys = self
            .series
            .iter()
            .flat_map(|s| s.y.iter().copied())
            .chain(self.references.iter().map(|r| r.value))
            .filter(finite);
        let (mut ymin, mut ymax) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
        if ymax.partial_cmp(&ymin) != Some(std::cmp::Ordering::Greater) {
            ymin -= 1.0;
            ymax += 1.0;
        }
        let pad = 0.05 * (ymax - ymin);
        ymin -= pad;
        ymax += pad;
        let xmax = if xmax > xmin { xmax } else { xmin + 1.0 };
        // Markers keep clear of the frame: a scatter plot gets the same 5 % margin in x as
        // every plot has in y.
        let (xmin, xmax) = if self.series.iter().any(|s| s.draw == Draw::Marker) {
            let pad = 0.05 * (xmax - xmin);
            (xmin - pad, xmax + pad)
        } else {
            (xmin, xmax)
        };
        let px = |x: f64| l + (x - xmin) / (xmax - xmin) * (w - l - r);
        let py = |y: f64| h - b - (y - ymin) / (ymax - ymin) * (h - t - b);
        let mut s = String::new();
        let _ = writeln!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="13">"#
        );
        let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
        let _ = writeln!(
            s,
            r#"<text x="{}" y="24" text-anchor="middle" font-size="16">{}</text>"#,
            (l + w - r) / 2.0,
            esc(&self.title)
        );
        let _ = writeln!(
            s,
            r##"<rect x="{l}" y="{t}" width="{}" height="{}" fill="none" stroke="#444"/>"##,
            w - l - r,
            h - t - b
        );
        for v in nice_ticks(xmin, xmax, 8) {
            let x = px(v);
            let _ = writeln!(
                s,
                r##"<line x1="{x}" y1="{}" x2="{x}" y2="{}" stroke="#ddd"/><text x="{x}" y="{}" text-anchor="middle">{}</text>"##,
                t,
                h - b,
                h - b + 18.0,
                fmt_tick(v)
            );
        }
        for v in nice_ticks(ymin, ymax, 6) {
            let y = py(v);
            let _ = writeln!(
                s,
                r##"<line x1="{l}" y1="{y}" x2="{}" y2="{y}" stroke="#ddd"/><text x="{}" y="{}" text-anchor="end">{}</text>"##,
                w - r,
                l - 6.0,
                y + 4.0,
                fmt_tick(v)
            );
        }
        let _ = writeln!(
            s,
            r#"<text x="{}" y="{}" text-anchor="middle">{}</text>"#,
            (l + w - r) / 2.0,
            h - 15.0,
            esc(&self.x_label)
        );
        let _ = writeln!(
            s,
            r#"<text x="20" y="{}" text-anchor="middle" transform="rotate(-90 20 {})">{}</text>"#,
            (t + h - b) / 2.0,
            (t + h - b) / 2.0,
            esc(&self.y_label)
        );
        // Level lines under the series, their labels over them (with a white halo) so a
        // trajectory that settles on its set-point does not hide the label.
        let levels: Vec<(&Level, f64, &str, f64, &str)> = self
            .references
            .iter()
            .filter(|level| level.value.is_finite())
            .map(|level| {
                let (stroke, x, anchor) = match level.kind {
                    LevelKind::Target => ("#555", w - r - 6.0, "end"),
                    LevelKind::Limit => ("#b22222", l + 6.0, "start"),
                };
                (level, py(level.value), stroke, x, anchor)
            })
            .collect();
        for (level, y, stroke, _, _) in &levels {
            let dash = match level.kind {
                LevelKind::Target => "7,4",
                LevelKind::Limit => "2,3",
            };
            let _ = writeln!(
                s,
                r##"<line x1="{l}" y1="{y:.2}" x2="{}" y2="{y:.2}" stroke="{stroke}" stroke-width="1.2" stroke-dasharray="{dash}"/>"##,
                w - r,
            );
        }
        for (k, ser) in self.series.iter().enumerate() {
            let color = COLORS[k % COLORS.len()];
            let ly = t + 20.0 + 20.0 * k as f64;
            if ser.draw == Draw::Marker {
                for (x, y) in ser.x.iter().zip(&ser.y) {
                    if x.is_finite() && y.is_finite() {
                        let _ = writeln!(
                            s,
                            r#"<circle cx="{:.2}" cy="{:.2}" r="4" fill="{color}" fill-opacity="0.75"/>"#,
                            px(*x),
                            py(*y)
                        );
                    }
                }
                let _ = writeln!(
                    s,
                    r#"<circle cx="{}" cy="{ly}" r="4" fill="{color}"/><text x="{}" y="{}">{}</text>"#,
                    w - r + 22.0,
                    w - r + 40.0,
                    ly + 4.0,
                    esc(&ser.label)
                );
                continue;
            }
            let _ = writeln!(
                s,
                r#"<path fill="none" stroke="{color}" stroke-width="1.5" stroke-linejoin="round" d="{}"/>"#,
                series_path(ser, px, py)
            );
            let _ = writeln!(
                s,
                r#"<line x1="{}" y1="{ly}" x2="{}" y2="{ly}" stroke="{color}" stroke-width="2"/><text x="{}" y="{}">{}</text>"#,
                w - r + 10.0,
                w - r + 35.0,
                w - r + 40.0,
                ly + 4.0,
                esc(&ser.label)
            );
        }
        for (level, y, stroke, x, anchor) in &levels {
            let text = level.text();
            // A white box under the label (about 6.8 px per character at 12 px) keeps it
            // legible where trajectories cross it.
            let width = 6.8 * text.chars().count() as f64 + 4.0;
            let x0 = if *anchor == "end" {
                x - width + 2.0
            } else {
                x - 2.0
            };
            let _ = writeln!(
                s,
                r##"<rect x="{x0:.2}" y="{:.2}" width="{width:.2}" height="14" fill="white" fill-opacity="0.85"/><text x="{x}" y="{:.2}" text-anchor="{anchor}" fill="{stroke}" font-size="12">{}</text>"##,
                y - 16.0,
                y - 5.0,
                esc(&text)
            );
        }
        s += "</svg>\n";
        s
    }
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// Write `<stem>.svg` and, with `rsvg-convert` (Debian's librsvg2-bin, installed by
/// scripts/setup.sh), `<stem>.png`. Returns a note when the PNG could not be made.
pub fn write_figure(
    dir: &std::path::Path,
    stem: &str,
    plot: &Plot,
) -> anyhow::Result<Option<String>> {
    let svg = dir.join(format!("{stem}.svg"));
    crate::io::write_atomic(&svg, plot.to_svg().as_bytes())?;
    let png = dir.join(format!("{stem}.png"));
    let tmp = dir.join(format!(".{stem}.png.tmp"));
    match std::process::Command::new("rsvg-convert").arg("-o").arg(&tmp).arg(&svg).status() {
        Ok(s) if s.success() => {
            std::fs::rename(&tmp, &png)?;
            Ok(None)
        }
        Ok(s) => {
            let _ = std::fs::remove_file(&tmp);
            Ok(Some(format!("PNG of {stem} not written: rsvg-convert exited with {s}")))
        }
        Err(_) => Ok(Some(format!("PNG of {stem} not written: rsvg-convert not found (scripts/setup.sh installs librsvg2-bin)"))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn three(draw: Draw, x: Vec<f64>) -> Series {
        Series {
            label: "u".into(),
            x,
            y: vec![1.0, 3.0, 2.0],
            draw,
        }
    }

    /// The 3-sample input held to x = 3, with the given levels, as an SVG document.
    fn staircase_svg(references: Vec<Level>) -> String {
        Plot {
            title: "t".into(),
            x_label: "time [min]".into(),
            y_label: "u [-]".into(),
            series: vec![three(Draw::Step, vec![0.0, 1.0, 2.0, 3.0])],
            references,
        }
        .to_svg()
    }

    /// Hand-drawn: u = 1 on [0, 1), 3 on [1, 2), 2 on [2, 3) is the staircase
    /// (0,1)-(1,1)-(1,3)-(2,3)-(2,2)-(3,2).
    #[test]
    fn step_path_holds_each_value_over_its_interval() {
        let id = |v: f64| v;
        let d = series_path(&three(Draw::Step, vec![0.0, 1.0, 2.0, 3.0]), id, id);
        assert_eq!(d, "M0.00,1.00 H1.00 V3.00 H2.00 V2.00 H3.00");
        // Without the end of the last interval the last value is a point at its x.
        let d = series_path(&three(Draw::Step, vec![0.0, 1.0, 2.0]), id, id);
        assert_eq!(d, "M0.00,1.00 H1.00 V3.00 H2.00 V2.00");
        // The same samples as a sampled signal: straight segments.
        let d = series_path(&three(Draw::Line, vec![0.0, 1.0, 2.0]), id, id);
        assert_eq!(d, "M0.00,1.00 L1.00,3.00 L2.00,2.00");
        // A missing sample breaks the staircase.
        let mut ser = three(Draw::Step, vec![0.0, 1.0, 2.0, 3.0]);
        ser.y[1] = f64::NAN;
        let d = series_path(&ser, id, id);
        assert_eq!(d, "M0.00,1.00 H1.00 M2.00,2.00 H3.00");
    }

    /// The staircase in the full figure, in pixels computed by hand from the layout: the plot
    /// area is x in [90, 900 - 200] = [90, 700] px and y in [40, 500 - 60] = [40, 440] px; the
    /// data span x in [0, 3] and y in [1, 3] widened by 5 % each side to [0.9, 3.1]. So
    /// px(x) = 90 + 610 x / 3 and py(y) = 440 - 400 (y - 0.9) / 2.2:
    /// px = 90, 293.33, 496.67, 700; py(1) = 421.82, py(3) = 58.18, py(2) = 240.
    #[test]
    fn step_series_in_the_figure_is_a_staircase_in_pixels() {
        let svg = staircase_svg(vec![]);
        assert!(
            svg.contains(r#"d="M90.00,421.82 H293.33 V58.18 H496.67 V240.00 H700.00""#),
            "{svg}"
        );
    }

    /// A limit at 3 and a target at 2 (both inside the data range above): drawn at
    /// py(3) = 58.18 and py(2) = 240 px, labelled with name and compact value.
    #[test]
    fn levels_are_labelled_lines_at_their_values() {
        let svg = staircase_svg(vec![
            Level::limit("upper bound", 3.0),
            Level::target("u_s", 2.0),
        ]);
        assert!(
            svg.contains(r##"y1="58.18" x2="700" y2="58.18" stroke="#b22222""##),
            "{svg}"
        );
        assert!(svg.contains(">upper bound = 3</text>"), "{svg}");
        assert!(
            svg.contains(r##"y1="240.00" x2="700" y2="240.00" stroke="#555""##),
            "{svg}"
        );
        assert!(svg.contains(">u_s = 2</text>"), "{svg}");
        assert_eq!(Level::target("y_s", 5526.0012).text(), "y_s = 5526");
        assert_eq!(Level::target("u_s", -0.86237).text(), "u_s = -0.8624");
        assert_eq!(Level::limit("KLa5 max", 240.0).text(), "KLa5 max = 240");
        assert_eq!(Level::limit("big", 1e300).text(), "big = 1e300");
        assert_eq!(Level::limit("small", 1.25e-7).text(), "small = 1.25e-7");
    }
}
