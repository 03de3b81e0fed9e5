//! PSD overlay plots, log–log, rendered to SVG text and PNG files with the
//! DejaVu Sans font compiled in.

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;

/// One curve of a PSD plot.
pub struct Curve<'a> {
    pub label: String,
    pub f_hz: &'a [f64],
    pub value: &'a [f64],
    pub color: RGBColor,
}

/// What to draw.
pub struct PsdPlot<'a> {
    pub title: String,
    pub y_label: String,
    pub curves: Vec<Curve<'a>>,
    pub f_range_hz: (f64, f64),
    /// Shaded band (the paper's 0.79–2.6 Hz), if any.
    pub band_hz: Option<(f64, f64)>,
}

/// Colours for up to four curves (measured/rubber, simulated/hydraulic, pneumatic, …).
pub const PALETTE: [RGBColor; 4] =
    [RGBColor(31, 119, 180), RGBColor(214, 39, 40), RGBColor(44, 160, 44), RGBColor(148, 103, 189)];

static FONT: Once = Once::new();

fn register_font() {
    FONT.call_once(|| {
        // The bytes are compiled in and known to be a valid TrueType font.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            include_bytes!("../../assets/fonts/DejaVuSans.ttf"),
        );
    });
}

/// Plot-rendering failure.
#[derive(Debug, thiserror::Error)]
#[error("plot `{title}`: {message}")]
pub struct PlotError {
    pub title: String,
    pub message: String,
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, plotters::coord::Shift>, p: &PsdPlot) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let (f0, f1) = p.f_range_hz;
    let mut lo = f64::INFINITY;
    let mut hi = 0.0f64;
    for c in &p.curves {
        for (f, v) in c.f_hz.iter().zip(c.value) {
            if *f >= f0 && *f <= f1 && *v > 0.0 && v.is_finite() {
                lo = lo.min(*v);
                hi = hi.max(*v);
            }
        }
    }
    if !(hi > 0.0) {
        lo = 1e-6;
        hi = 1.0;
    }
    // Ten decades are plenty; lower values are left out rather than drawn
    // as a flat line along the axis.
    let lo = lo.max(hi * 1e-10);
    let (y0, y1) = (lo / 2.0, hi * 3.0);
    let mut chart = ChartBuilder::on(&root)
        .caption(&p.title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(72)
        .build_cartesian_2d((f0..f1).log_scale(), (y0..y1).log_scale())
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("frequency [Hz]")
        .y_desc(p.y_label.as_str())
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .light_line_style(RGBColor(235, 235, 235))
        .x_label_formatter(&|v| format!("{v}"))
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .draw()
        .map_err(|e| e.to_string())?;
    if let Some((b0, b1)) = p.band_hz {
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(b0, y0), (b1, y1)],
                RGBColor(255, 193, 7).mix(0.18).filled(),
            )))
            .map_err(|e| e.to_string())?;
    }
    for c in &p.curves {
        let pts =
            c.f_hz.iter().zip(c.value).filter(|(f, v)| **f >= f0 && **f <= f1 && **v >= y0).map(|(f, v)| (*f, *v));
        let color = c.color;
        chart
            .draw_series(LineSeries::new(pts, color.stroke_width(2)))
            .map_err(|e| e.to_string())?
            .label(c.label.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(3)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())?;
    root.present().map_err(|e| e.to_string())?;
    Ok(())
}

/// Renders to an SVG document.
pub fn svg(p: &PsdPlot, size: (u32, u32)) -> Result<String, PlotError> {
    register_font();
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, size).into_drawing_area();
        draw(root, p).map_err(|message| PlotError { title: p.title.clone(), message })?;
    }
    Ok(s)
}

/// Renders to a PNG file.
pub fn png(p: &PsdPlot, size: (u32, u32), path: &Path) -> Result<(), PlotError> {
    register_font();
    let root = BitMapBackend::new(path, size).into_drawing_area();
    draw(root, p).map_err(|message| PlotError { title: p.title.clone(), message })
}
