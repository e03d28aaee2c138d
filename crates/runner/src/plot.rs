//! PNG plots of results (plotters drawing into a buffer, written with `image`).

use anyhow::{Context as _, Result};
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

/// DejaVu Sans (Bitstream Vera licence), embedded so plots have text on any machine.
static FONT: &[u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The font is embedded and valid; a failure would only lose the text, not the plot.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// Plot recall against IoU threshold, one line per method, and write it as a PNG.
pub fn recall_vs_iou(path: &Path, series: &[(String, Vec<(f64, f64)>)]) -> Result<()> {
    register_font();
    let (w, h) = (800u32, 560u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
        let mut chart = ChartBuilder::on(&root)
            .caption("Recall vs IoU threshold", ("sans-serif", 26))
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(60)
            .build_cartesian_2d(0.5f64..1.0f64, 0.0f64..1.0f64)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .x_desc("IoU threshold")
            .y_desc("recall")
            .label_style(("sans-serif", 16))
            .draw()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        for (k, (name, pts)) in series.iter().enumerate() {
            let c = countertop_record::palette(k + 3);
            let color = RGBColor(c[0], c[1], c[2]);
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(3)))
                .map_err(|e| anyhow::anyhow!("{e}"))?
                .label(name.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(3)));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 16))
            .draw()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    image::save_buffer(path, &buf, w, h, image::ExtendedColorType::Rgb8)
        .with_context(|| format!("writing {}", path.display()))
}

/// One point of [`recall_vs_proposals`]: a method's proposals per frame and its recall.
#[derive(Debug, Clone)]
pub struct MethodPoint {
    /// What the legend calls it (`multi_view (Table 2)`).
    pub label: String,
    /// Proposals per frame (> 0; the x axis is logarithmic).
    pub proposals_per_frame: f64,
    /// Recall at IoU 0.5, in [0, 1].
    pub recall: f64,
    /// The paper's point (a hollow marker) rather than ours (a filled one).
    pub paper: bool,
}

/// Recall at IoU 0.5 against proposals per frame, one point per method (ours filled, the
/// paper's hollow, each labelled), proposals on a logarithmic axis; written as a PNG.
pub fn recall_vs_proposals(path: &Path, points: &[MethodPoint]) -> Result<()> {
    register_font();
    let (w, h) = (900u32, 600u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let err = |e: &dyn std::fmt::Display| anyhow::anyhow!("{e}");
    let finite: Vec<&MethodPoint> = points
        .iter()
        .filter(|p| p.proposals_per_frame > 0.0 && p.proposals_per_frame.is_finite() && p.recall.is_finite())
        .collect();
    let lo = finite.iter().map(|p| p.proposals_per_frame).fold(f64::INFINITY, f64::min).min(10.0);
    let hi = finite.iter().map(|p| p.proposals_per_frame).fold(0.0, f64::max).max(100.0);
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption("Recall at IoU 0.5 against proposals per frame", ("sans-serif", 24))
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(60)
            .build_cartesian_2d((lo / 1.5..hi * 1.5).log_scale(), 0.0f64..1.0f64)
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .x_desc("proposals per frame (log scale)")
            .y_desc("recall at IoU 0.5")
            .label_style(("sans-serif", 16))
            .draw()
            .map_err(|e| err(&e))?;
        for (k, p) in finite.iter().enumerate() {
            let c = countertop_record::palette(k + 3);
            let color = RGBColor(c[0], c[1], c[2]);
            let style = if p.paper { color.stroke_width(3) } else { color.filled() };
            let at = (p.proposals_per_frame, p.recall);
            chart
                .draw_series(std::iter::once(Circle::new(at, 8, style)))
                .map_err(|e| err(&e))?
                .label(p.label.clone())
                .legend(move |(x, y)| Circle::new((x + 10, y), 6, style));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .draw()
            .map_err(|e| err(&e))?;
        root.present().map_err(|e| err(&e))?;
    }
    image::save_buffer(path, &buf, w, h, image::ExtendedColorType::Rgb8)
        .with_context(|| format!("writing {}", path.display()))
}

/// Average precision per class as horizontal grouped bars: a group per class (`classes`, top
/// to bottom), a bar per series (`(name, AP per class in [0, 1], None where absent)`); written
/// as a PNG.
pub fn ap_per_class(path: &Path, title: &str, classes: &[String], series: &[(String, Vec<Option<f64>>)]) -> Result<()> {
    register_font();
    let n = classes.len().max(1);
    let (w, h) = (900u32, (120 + n * (12 * series.len().max(1) + 14)) as u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let err = |e: &dyn std::fmt::Display| anyhow::anyhow!("{e}");
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 24))
            .margin(16)
            .x_label_area_size(44)
            .y_label_area_size(190)
            .build_cartesian_2d(0.0f64..1.0f64, 0.0f64..n as f64)
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .disable_y_mesh()
            .y_label_formatter(&|_| String::new())
            .x_desc("average precision")
            .label_style(("sans-serif", 15))
            .draw()
            .map_err(|e| err(&e))?;
        let m = series.len().max(1) as f64;
        for (s, (name, values)) in series.iter().enumerate() {
            let c = countertop_record::palette(s + 3);
            let color = RGBColor(c[0], c[1], c[2]);
            let bars = values.iter().enumerate().filter_map(|(k, v)| {
                let v = (*v)?;
                let top = (n - k) as f64 - 0.1 - s as f64 * 0.8 / m;
                Some(Rectangle::new([(0.0, top - 0.8 / m), (v.clamp(0.0, 1.0), top)], color.filled()))
            });
            chart
                .draw_series(bars)
                .map_err(|e| err(&e))?
                .label(name.clone())
                .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 20, y + 6)], color.filled()));
        }
        // Class k's group spans [n-k-1, n-k) on the y axis; its name goes left of the axis.
        for (k, name) in classes.iter().enumerate() {
            let (_, y) = chart.backend_coord(&(0.0, (n - k) as f64 - 0.5));
            root.draw(&Text::new(name.clone(), (16, y - 8), ("sans-serif", 15).into_font())).map_err(|e| err(&e))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .draw()
            .map_err(|e| err(&e))?;
        root.present().map_err(|e| err(&e))?;
    }
    image::save_buffer(path, &buf, w, h, image::ExtendedColorType::Rgb8)
        .with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;

    fn non_white_pixels(path: &Path) -> usize {
        let img = image::open(path).unwrap().to_rgb8();
        img.pixels().filter(|p| p.0 != [255, 255, 255]).count()
    }

    #[test]
    fn the_figures_draw_their_points_and_bars() {
        let dir = tempfile::tempdir().unwrap();
        let pts = |recall: f64| {
            vec![
                MethodPoint { label: "ours".into(), proposals_per_frame: 1900.0, recall, paper: false },
                MethodPoint { label: "paper".into(), proposals_per_frame: 3000.0, recall: 0.858, paper: true },
            ]
        };
        let a = dir.path().join("a.png");
        recall_vs_proposals(&a, &pts(0.876)).unwrap();
        assert!(non_white_pixels(&a) > 1000);
        // A point elsewhere draws another picture.
        let b = dir.path().join("b.png");
        recall_vs_proposals(&b, &pts(0.2)).unwrap();
        assert_ne!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());

        let classes = vec!["coca cola".to_string(), "red bull".to_string()];
        let c = dir.path().join("c.png");
        let empty = dir.path().join("empty.png");
        ap_per_class(&c, "AP", &classes, &[("t".into(), vec![Some(0.9), Some(0.5)])]).unwrap();
        ap_per_class(&empty, "AP", &classes, &[("t".into(), vec![Some(0.0), None])]).unwrap();
        // Bars are coloured area: a long bar adds many pixels over an absent one.
        assert!(non_white_pixels(&c) > non_white_pixels(&empty) + 5000);
    }
}
