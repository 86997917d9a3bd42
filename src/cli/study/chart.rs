//! The study's charts, drawn with plotters into an SVG and a PNG of the same content.
//!
//! Log axes are drawn as linear axes over `log10` of the values with tick labels written back
//! as plain numbers, so one drawing routine serves log–log trade-off charts, log–linear
//! stability charts and linear orbit charts.

use std::path::Path;
use std::sync::Once;

use anyhow::{Result, anyhow};
use kasumi_core::io::image_io::write_atomic;
use plotters::coord::Shift;
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;

/// The font of the PNG charts (DejaVu Sans, shipped in `assets/fonts/` under its licence); the
/// SVG names the family and lets the viewer's fonts draw it.
static FONT: &[u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");
const FAMILY: &str = "sans-serif";

/// How a series is marked.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Marker {
    /// Filled circles.
    Circle,
    /// Filled triangles.
    Triangle,
    /// Crosses.
    Cross,
}

/// One named set of points in one colour.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend text.
    pub name: String,
    /// `(x, y)` in data units.
    pub points: Vec<(f64, f64)>,
    /// Marker of each point.
    pub marker: Marker,
    /// Joins the points in order with a line.
    pub line: bool,
    /// Colour.
    pub color: RGBColor,
}

/// A chart: axes, series, an optional horizontal bar (the 3% goal) and the Pareto front.
#[derive(Clone, Debug, Default)]
pub struct Chart {
    /// Title, top.
    pub title: String,
    /// Second line under the title (how the reference was made).
    pub subtitle: String,
    /// Axis descriptions.
    pub x_label: String,
    /// Axis descriptions.
    pub y_label: String,
    /// Log scale on x.
    pub x_log: bool,
    /// Log scale on y.
    pub y_log: bool,
    /// The data.
    pub series: Vec<Series>,
    /// A dashed horizontal line at this y with its label.
    pub bar: Option<(f64, String)>,
    /// The Pareto front, cheapest first, each point with its label.
    pub front: Vec<(f64, f64, String)>,
}

/// Colours of the methods, shared by every chart.
pub const SPLAT: RGBColor = RGBColor(31, 119, 180);
/// Reference colour.
pub const REFERENCE: RGBColor = RGBColor(255, 127, 14);
/// Mitsuba colour.
pub const MITSUBA: RGBColor = RGBColor(44, 160, 44);
/// A fourth colour for further series.
pub const OTHER: RGBColor = RGBColor(148, 103, 189);

impl Chart {
    /// Writes `stem.svg` and `stem.png` (1000×640 pixels).
    pub fn write(&self, stem: &Path) -> Result<()> {
        // Both backends lay text out with the registered font (the SVG then names the family).
        static REGISTER: Once = Once::new();
        REGISTER.call_once(|| {
            // The bytes are a valid font (tested); should they not be, drawing fails with a
            // "font unavailable" error rather than a wrong chart.
            let _ = plotters::style::register_font(FAMILY, FontStyle::Normal, FONT);
        });
        let size = (1000, 640);
        let mut svg = String::new();
        self.draw(SVGBackend::with_string(&mut svg, size).into_drawing_area())?;
        write_atomic(&stem.with_extension("svg"), |f| std::io::Write::write_all(f, svg.as_bytes()))?;

        let mut rgb = vec![0u8; (size.0 * size.1 * 3) as usize];
        self.draw(BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area())?;
        let png = image::RgbImage::from_raw(size.0, size.1, rgb).ok_or_else(|| anyhow!("chart buffer size"))?;
        write_atomic(&stem.with_extension("png"), |f| {
            png.write_to(&mut std::io::BufWriter::new(f), image::ImageFormat::Png).map_err(std::io::Error::other)
        })?;
        Ok(())
    }

    fn draw<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE).map_err(err::<DB>)?;
        let (title, body) = root.split_vertically(56);
        title.draw(&Text::new(self.title.clone(), (16, 8), (FAMILY, 22).into_font())).map_err(err::<DB>)?;
        let grey = (FAMILY, 14).into_font().color(&RGBColor(90, 90, 90));
        title.draw(&Text::new(self.subtitle.clone(), (16, 34), grey)).map_err(err::<DB>)?;
        let finite = |p: &&(f64, f64)| p.0.is_finite() && p.1.is_finite();
        let data: Vec<(f64, f64)> = self.series.iter().flat_map(|s| s.points.iter().filter(finite).copied()).collect();
        let xs = span(data.iter().map(|p| p.0), self.x_log);
        let ys = span(data.iter().map(|p| p.1).chain(self.bar.iter().map(|b| b.0)), self.y_log);
        match (self.x_log, self.y_log) {
            (true, true) => self.plot(&body, (xs.0..xs.1).log_scale(), (ys.0..ys.1).log_scale()),
            (false, true) => self.plot(&body, xs.0..xs.1, (ys.0..ys.1).log_scale()),
            (true, false) => self.plot(&body, (xs.0..xs.1).log_scale(), ys.0..ys.1),
            (false, false) => self.plot(&body, xs.0..xs.1, ys.0..ys.1),
        }?;
        root.present().map_err(err::<DB>)?;
        Ok(())
    }

    /// Axes, series, bar and front in the coordinates `x` and `y` (linear or logarithmic).
    fn plot<DB, X, Y>(&self, area: &DrawingArea<DB, Shift>, x: X, y: Y) -> Result<()>
    where
        DB: DrawingBackend,
        DB::ErrorType: 'static,
        X: AsRangedCoord<Value = f64>,
        Y: AsRangedCoord<Value = f64>,
        X::CoordDescType: ValueFormatter<f64>,
        Y::CoordDescType: ValueFormatter<f64>,
    {
        let mut chart = ChartBuilder::on(area)
            .margin(16)
            .x_label_area_size(44)
            .y_label_area_size(64)
            .build_cartesian_2d(x, y)
            .map_err(err::<DB>)?;
        let (x0, x1) = (chart.x_range().start, chart.x_range().end);
        chart
            .configure_mesh()
            .x_desc(self.x_label.clone())
            .y_desc(self.y_label.clone())
            .x_label_formatter(&|v| number(*v))
            .y_label_formatter(&|v| number(*v))
            .label_style((FAMILY, 13))
            .axis_desc_style((FAMILY, 15))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(err::<DB>)?;
        if let Some((level, label)) = &self.bar {
            let style = ShapeStyle::from(&RED).stroke_width(1);
            chart
                .draw_series(DashedLineSeries::new(vec![(x0, *level), (x1, *level)], 6, 4, style))
                .map_err(err::<DB>)?
                .label(label.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RED));
        }
        if self.front.len() > 1 {
            let line: Vec<(f64, f64)> = self.front.iter().map(|p| (p.0, p.1)).collect();
            chart
                .draw_series(LineSeries::new(line, BLACK.stroke_width(1)))
                .map_err(err::<DB>)?
                .label("Pareto front")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK));
        }
        for s in &self.series {
            let pts: Vec<(f64, f64)> =
                s.points.iter().filter(|p| p.0.is_finite() && p.1.is_finite()).copied().collect();
            let color = s.color;
            if s.line && pts.len() > 1 {
                chart.draw_series(LineSeries::new(pts.clone(), color.stroke_width(2))).map_err(err::<DB>)?;
            }
            let marker = s.marker;
            chart
                .draw_series(pts.iter().map(move |&p| mark(marker, p, color)))
                .map_err(err::<DB>)?
                .label(s.name.clone())
                .legend(move |(x, y)| mark(marker, (x + 9, y), color));
        }
        // Labels of front points closer than 60 px to the last labelled one would overprint it.
        let mut last: Option<(i32, i32)> = None;
        for (x, y, label) in &self.front {
            let at = chart.backend_coord(&(*x, *y));
            if last.is_some_and(|l| (l.0 - at.0).pow(2) + (l.1 - at.1).pow(2) < 60 * 60) {
                continue;
            }
            last = Some(at);
            let text = Text::new(label.clone(), (6, -16), (FAMILY, 12).into_font());
            chart.draw_series(std::iter::once(EmptyElement::at((*x, *y)) + text)).map_err(err::<DB>)?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font((FAMILY, 13))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .draw()
            .map_err(err::<DB>)?;
        Ok(())
    }
}

fn err<DB: DrawingBackend>(e: DrawingAreaErrorKind<DB::ErrorType>) -> anyhow::Error
where
    DB::ErrorType: 'static,
{
    anyhow!("drawing the chart: {e:?}")
}

/// The axis range of `values` with a margin: a fifth of a decade on a log axis (positive
/// values only), 6% of the span on a linear one; `(1, 10)` or `(0, 1)` without data.
fn span(values: impl Iterator<Item = f64>, log: bool) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite() && (!log || *v > 0.0))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    match (lo.is_finite(), log) {
        (false, true) => (1.0, 10.0),
        (false, false) => (0.0, 1.0),
        // More room on the right of a log axis, where the front's labels run out.
        (true, true) => (lo / 1.6, hi * 4.0),
        (true, false) => {
            let pad = 0.06 * (hi - lo).max(1e-9 + 0.1 * hi.abs());
            (lo - pad, hi + pad)
        }
    }
}

/// A marker element at `p` (data or pixel coordinates, whichever the caller draws in).
fn mark<DB: DrawingBackend, C: Clone + 'static>(m: Marker, p: C, color: RGBColor) -> DynElement<'static, DB, C> {
    let style = color.filled();
    match m {
        Marker::Circle => Circle::new(p, 5, style).into_dyn(),
        Marker::Triangle => TriangleMarker::new(p, 6, style).into_dyn(),
        Marker::Cross => Cross::new(p, 5, color.stroke_width(2)).into_dyn(),
    }
}

/// A tick label: three significant digits, no exponent between 0.001 and 10⁶.
fn number(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let a = v.abs();
    if !(1e-3..1e6).contains(&a) {
        return format!("{v:.1e}");
    }
    let digits = (2 - a.log10().floor() as i32).max(0) as usize;
    let s = format!("{v:.digits$}");
    if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.').to_string() } else { s }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_labels_are_short() {
        assert_eq!(number(0.0316), "0.0316");
        assert_eq!(number(3.0), "3");
        assert_eq!(number(1234.6), "1235");
        assert_eq!(number(0.5), "0.5");
        assert_eq!(number(2.5e-5), "2.5e-5");
    }

    #[test]
    fn charts_write_valid_svg_and_png() {
        assert!(ab_glyph_font_is_valid());
        let dir = tempfile::tempdir().unwrap();
        let chart = Chart {
            title: "test".into(),
            subtitle: "sub".into(),
            x_label: "seconds".into(),
            y_label: "relL2 (%)".into(),
            x_log: true,
            y_log: true,
            series: vec![Series {
                name: "splat".into(),
                points: vec![(0.1, 5.0), (1.0, 1.0), (10.0, f64::NAN)],
                marker: Marker::Circle,
                line: false,
                color: SPLAT,
            }],
            bar: Some((3.0, "3%".into())),
            front: vec![(0.1, 5.0, "a".into()), (1.0, 1.0, "b".into())],
        };
        let stem = dir.path().join("chart");
        chart.write(&stem).unwrap();
        let svg = std::fs::read_to_string(stem.with_extension("svg")).unwrap();
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>") && svg.contains("splat"));
        let png = image::open(stem.with_extension("png")).unwrap();
        assert_eq!((png.width(), png.height()), (1000, 640));
        // Something besides the white background was drawn.
        assert!(png.to_rgb8().pixels().filter(|p| p.0 != [255, 255, 255]).count() > 5000);
    }

    fn ab_glyph_font_is_valid() -> bool {
        plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_ok()
    }
}
