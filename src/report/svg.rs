//! Minimal SVG line plots (no dependencies): one panel, several labelled series, axis labels
//! with units, optional horizontal reference lines (set-points).
use std::fmt::Write;

pub struct Series {
    pub label: String,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
}

pub struct Plot {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    /// (label, y value) of dashed horizontal lines.
    pub references: Vec<(String, f64)>,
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

fn fmt_tick(v: f64) -> String {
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
            .chain(self.references.iter().map(|r| r.1))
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
        for (label, v) in &self.references {
            let y = py(*v);
            let _ = writeln!(
                s,
                r##"<line x1="{l}" y1="{y}" x2="{}" y2="{y}" stroke="#888" stroke-dasharray="6,4"/><text x="{}" y="{}" fill="#555">{}</text>"##,
                w - r,
                w - r + 6.0,
                y + 4.0,
                esc(label)
            );
        }
        for (k, ser) in self.series.iter().enumerate() {
            let color = COLORS[k % COLORS.len()];
            let pts: Vec<String> = ser
                .x
                .iter()
                .zip(&ser.y)
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .map(|(x, y)| format!("{:.2},{:.2}", px(*x), py(*y)))
                .collect();
            let _ = writeln!(
                s,
                r#"<polyline fill="none" stroke="{color}" stroke-width="1.5" points="{}"/>"#,
                pts.join(" ")
            );
            let ly = t + 20.0 + 20.0 * k as f64;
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
