//! The figure's formats and size, and the SVG rendered to PNG (resvg) and PDF (svg2pdf) with the font
//! embedded in this crate, so that a machine without fonts draws the same text.

use std::fmt;
use std::str::FromStr;
use std::sync::Arc;

use resvg::usvg;

/// DejaVu Sans 2.37 (Bitstream Vera licence with public-domain DejaVu changes; the licence is
/// `crates/bbk-cli/fonts/DejaVuSans-LICENSE.txt`). The PNG and PDF figures use it and nothing else:
/// no system font is looked up.
pub static FONT: &[u8] = include_bytes!("../../fonts/DejaVuSans.ttf");

/// The family name inside [`FONT`]; the SVG's generic `sans-serif` is mapped to it.
pub const FONT_FAMILY: &str = "DejaVu Sans";

/// A file format of the figures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FigureFormat {
    /// The SVG plotters draws (text in the viewer's sans-serif font).
    Svg,
    /// The SVG rendered to pixels at the figure's size.
    Png,
    /// The SVG converted to one PDF page, 1 pixel = 1 point, the text embedded in DejaVu Sans.
    Pdf,
}

impl FigureFormat {
    /// Every format, in the order of the help text.
    pub const ALL: [FigureFormat; 3] = [FigureFormat::Svg, FigureFormat::Png, FigureFormat::Pdf];

    /// The file name extension (also the name on the command line).
    pub fn extension(self) -> &'static str {
        match self {
            FigureFormat::Svg => "svg",
            FigureFormat::Png => "png",
            FigureFormat::Pdf => "pdf",
        }
    }
}

/// What is wrong with a `--figure-format` or `--figure-size` value.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FigureOptionError {
    /// A format name that is not svg, png or pdf.
    UnknownFormat(String),
    /// A format listed twice.
    FormatTwice(FigureFormat),
    /// No format at all.
    NoFormat,
    /// Not `WIDTHxHEIGHT` with two whole numbers.
    SizeSyntax(String),
    /// A side outside the allowed pixels.
    SizeOutOfRange {
        /// "width" or "height".
        side: &'static str,
        /// The value given.
        value: u64,
        /// The smallest allowed.
        min: u32,
        /// The largest allowed.
        max: u32,
    },
}

impl fmt::Display for FigureOptionError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FigureOptionError::UnknownFormat(name) => {
                write!(
                    f,
                    "--figure-format: unknown format `{name}`; valid: svg, png, pdf"
                )
            }
            FigureOptionError::FormatTwice(format) => write!(
                f,
                "--figure-format: `{}` is listed twice",
                format.extension()
            ),
            FigureOptionError::NoFormat => {
                write!(f, "--figure-format: name at least one of svg, png, pdf")
            }
            FigureOptionError::SizeSyntax(text) => write!(
                f,
                "--figure-size: `{text}` is not WIDTHxHEIGHT in whole pixels (e.g. {})",
                FigureSize::default()
            ),
            FigureOptionError::SizeOutOfRange {
                side,
                value,
                min,
                max,
            } => write!(
                f,
                "--figure-size: the {side} {value} is outside {min}..={max} pixels"
            ),
        }
    }
}

impl std::error::Error for FigureOptionError {}

/// The comma-separated formats of `--figure-format`, in the order given, none twice.
///
/// # Errors
/// [`FigureOptionError`] naming the first bad entry.
pub fn parse_formats(text: &str) -> Result<Vec<FigureFormat>, FigureOptionError> {
    let mut formats = Vec::new();
    for name in text.split(',').map(str::trim).filter(|n| !n.is_empty()) {
        let format = FigureFormat::ALL
            .into_iter()
            .find(|f| f.extension() == name.to_ascii_lowercase())
            .ok_or_else(|| FigureOptionError::UnknownFormat(name.to_string()))?;
        if formats.contains(&format) {
            return Err(FigureOptionError::FormatTwice(format));
        }
        formats.push(format);
    }
    if formats.is_empty() {
        return Err(FigureOptionError::NoFormat);
    }
    Ok(formats)
}

/// The figure's size in pixels (PDF: points). Text, lines and markers scale with it relative to the
/// default 960 × 720, so a larger figure is the same figure at a higher resolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FigureSize {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
}

impl FigureSize {
    /// The smallest side: below it the two panels and the legend do not fit.
    pub const MIN: u32 = 320;
    /// The largest side (a PNG of 8000 × 8000 is 256 MB of pixels).
    pub const MAX: u32 = 8000;
}

impl Default for FigureSize {
    fn default() -> Self {
        FigureSize {
            width: 960,
            height: 720,
        }
    }
}

impl fmt::Display for FigureSize {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}x{}", self.width, self.height)
    }
}

impl FromStr for FigureSize {
    type Err = FigureOptionError;

    /// `WIDTHxHEIGHT` (`x`, `X` or `×`), each side a whole number in
    /// [`FigureSize::MIN`]..=[`FigureSize::MAX`].
    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let syntax = || FigureOptionError::SizeSyntax(text.to_string());
        let (w, h) = text.trim().split_once(['x', 'X', '×']).ok_or_else(syntax)?;
        let side = |name: &'static str, value: &str| -> Result<u32, FigureOptionError> {
            let value = value.trim();
            if value.is_empty() || !value.bytes().all(|b| b.is_ascii_digit()) {
                return Err(syntax());
            }
            let value: u64 = value.parse().unwrap_or(u64::MAX);
            match u32::try_from(value) {
                Ok(v) if (FigureSize::MIN..=FigureSize::MAX).contains(&v) => Ok(v),
                _ => Err(FigureOptionError::SizeOutOfRange {
                    side: name,
                    value,
                    min: FigureSize::MIN,
                    max: FigureSize::MAX,
                }),
            }
        };
        Ok(FigureSize {
            width: side("width", w)?,
            height: side("height", h)?,
        })
    }
}

/// A failure to render the SVG (none is expected for the SVG this crate draws).
#[derive(Debug)]
pub struct RenderError(String);

impl fmt::Display for RenderError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for RenderError {}

/// The bytes of the figure `svg` in `format`. The same SVG gives the same bytes: the renderers use
/// only the embedded font, no clock and no randomness.
///
/// # Errors
/// [`RenderError`] if the SVG cannot be parsed or rendered.
pub fn encode(svg: &str, format: FigureFormat) -> Result<Vec<u8>, RenderError> {
    if format == FigureFormat::Svg {
        return Ok(svg.as_bytes().to_vec());
    }
    let mut fonts = usvg::fontdb::Database::new();
    fonts.load_font_data(FONT.to_vec());
    // Every generic family resolves to the one embedded font.
    fonts.set_sans_serif_family(FONT_FAMILY);
    fonts.set_serif_family(FONT_FAMILY);
    fonts.set_monospace_family(FONT_FAMILY);
    let options = usvg::Options {
        font_family: FONT_FAMILY.to_string(),
        fontdb: Arc::new(fonts),
        ..usvg::Options::default()
    };
    let tree = usvg::Tree::from_str(svg, &options)
        .map_err(|e| RenderError(format!("reading the SVG: {e}")))?;
    match format {
        FigureFormat::Png => {
            let size = tree.size().to_int_size();
            let mut pixmap = resvg::tiny_skia::Pixmap::new(size.width(), size.height())
                .ok_or_else(|| RenderError(format!("no {size:?} pixel image")))?;
            resvg::render(
                &tree,
                resvg::tiny_skia::Transform::default(),
                &mut pixmap.as_mut(),
            );
            pixmap
                .encode_png()
                .map_err(|e| RenderError(format!("encoding the PNG: {e}")))
        }
        _ => svg2pdf::to_pdf(
            &tree,
            svg2pdf::ConversionOptions::default(),
            svg2pdf::PageOptions::default(),
        )
        .map(|pdf| sorted_resource_entries(&pdf))
        .map_err(|e| RenderError(format!("converting to PDF: {e}"))),
    }
}

/// `pdf` with the entries of its resource dictionaries in sorted order. svg2pdf 0.13 writes them
/// from a `std` `HashMap`, so their order (and nothing else) changes from one process to the next;
/// a dictionary's entries are unordered in PDF, and sorting lines of equal total length moves no byte
/// offset the cross-reference table holds. Stream contents are left alone.
fn sorted_resource_entries(pdf: &[u8]) -> Vec<u8> {
    let is_entry = |line: &[u8]| {
        let text = std::str::from_utf8(line).unwrap_or("");
        let body = text.trim_start_matches(' ');
        let parts: Vec<&str> = body.split(' ').collect();
        body.len() < text.len()
            && parts.len() == 4
            && parts[0].starts_with('/')
            && parts[1].bytes().all(|b| b.is_ascii_digit())
            && parts[2] == "0"
            && parts[3] == "R"
    };
    let mut out = Vec::with_capacity(pdf.len());
    let mut run: Vec<&[u8]> = Vec::new();
    let mut in_stream = false;
    let flush = |run: &mut Vec<&[u8]>, out: &mut Vec<u8>| {
        run.sort();
        for line in run.drain(..) {
            out.extend_from_slice(line);
        }
    };
    for line in pdf.split_inclusive(|&b| b == b'\n') {
        let bare = line.strip_suffix(b"\n").unwrap_or(line);
        if !in_stream && line.ends_with(b"\n") && is_entry(bare) {
            run.push(line);
            continue;
        }
        flush(&mut run, &mut out);
        out.extend_from_slice(line);
        if bare == b"stream" {
            in_stream = true;
        } else if in_stream && bare.ends_with(b"endstream") {
            in_stream = false;
        }
    }
    flush(&mut run, &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resource_entries_are_sorted_outside_streams_and_nothing_moves() {
        let pdf = b"<<\n  /XObject <<\n    /xo9 26 0 R\n    /xo10 24 0 R\n  >>\n>>\nstream\n    /b 2 0 R\n    /a 1 0 R\nendstream\n";
        let sorted = sorted_resource_entries(pdf);
        assert_eq!(sorted.len(), pdf.len());
        let text = String::from_utf8(sorted).expect("text");
        assert!(
            text.contains("    /xo10 24 0 R\n    /xo9 26 0 R\n"),
            "{text}"
        );
        assert!(
            text.contains("    /b 2 0 R\n    /a 1 0 R\n"),
            "a stream was touched: {text}"
        );
    }

    #[test]
    fn formats_are_a_comma_separated_list_of_svg_png_pdf() {
        assert_eq!(parse_formats("svg"), Ok(vec![FigureFormat::Svg]));
        assert_eq!(
            parse_formats(" png , PDF,svg"),
            Ok(vec![
                FigureFormat::Png,
                FigureFormat::Pdf,
                FigureFormat::Svg
            ])
        );
        assert_eq!(
            parse_formats("svg,jpeg"),
            Err(FigureOptionError::UnknownFormat("jpeg".into()))
        );
        assert_eq!(
            parse_formats("png,png"),
            Err(FigureOptionError::FormatTwice(FigureFormat::Png))
        );
        assert_eq!(parse_formats(""), Err(FigureOptionError::NoFormat));
        assert_eq!(parse_formats(" , "), Err(FigureOptionError::NoFormat));
        let message = parse_formats("gif").expect_err("unknown").to_string();
        assert!(
            message.contains("gif") && message.contains("svg, png, pdf"),
            "{message}"
        );
    }

    #[test]
    fn sizes_are_width_x_height_in_whole_pixels_within_bounds() {
        let size = |text: &str| text.parse::<FigureSize>();
        assert_eq!(
            size("1200x900"),
            Ok(FigureSize {
                width: 1200,
                height: 900
            })
        );
        assert_eq!(
            size(" 640X480 "),
            Ok(FigureSize {
                width: 640,
                height: 480
            })
        );
        assert_eq!(
            size("800×600"),
            Ok(FigureSize {
                width: 800,
                height: 600
            })
        );
        assert_eq!(
            size(&FigureSize::default().to_string()),
            Ok(FigureSize::default())
        );
        for bad in [
            "",
            "800",
            "800x",
            "x600",
            "800x600x2",
            "-800x600",
            "800.5x600",
            "axb",
            "8e2x600",
        ] {
            assert_eq!(
                size(bad),
                Err(FigureOptionError::SizeSyntax(bad.to_string())),
                "{bad}"
            );
        }
        assert!(matches!(
            size("100x600"),
            Err(FigureOptionError::SizeOutOfRange {
                side: "width",
                value: 100,
                ..
            })
        ));
        assert!(matches!(
            size("600x8001"),
            Err(FigureOptionError::SizeOutOfRange {
                side: "height",
                value: 8001,
                ..
            })
        ));
        assert!(matches!(
            size("600x99999999999999999999999"),
            Err(FigureOptionError::SizeOutOfRange { side: "height", .. })
        ));
        let message = size("10x10").expect_err("small").to_string();
        assert!(
            message.contains("width 10") && message.contains("320..=8000"),
            "{message}"
        );
    }

    /// A tiny SVG with text: the PNG has the SVG's size and some dark pixels where the text is, so the
    /// embedded font was found (without a font usvg drops the text and the image stays white).
    #[test]
    fn png_and_pdf_draw_the_text_with_the_embedded_font_and_are_deterministic() {
        let svg = r#"<svg xmlns="http://www.w3.org/2000/svg" width="120" height="40" viewBox="0 0 120 40"><rect width="120" height="40" fill="white"/><text x="4" y="28" font-family="sans-serif" font-size="24">2000</text></svg>"#;
        let png = encode(svg, FigureFormat::Png).expect("renders");
        assert_eq!(&png[1..4], b"PNG");
        // Width and height: big-endian at bytes 16..24 of the IHDR chunk.
        assert_eq!(
            u32::from_be_bytes([png[16], png[17], png[18], png[19]]),
            120
        );
        assert_eq!(u32::from_be_bytes([png[20], png[21], png[22], png[23]]), 40);
        let pixmap = resvg::tiny_skia::Pixmap::decode_png(&png).expect("a PNG");
        let dark = pixmap.pixels().iter().filter(|p| p.red() < 128).count();
        assert!(dark > 50, "{dark} dark pixels: the text was not drawn");
        assert_eq!(encode(svg, FigureFormat::Png).expect("renders"), png);
        let pdf = encode(svg, FigureFormat::Pdf).expect("converts");
        assert!(pdf.starts_with(b"%PDF-"));
        // The font is embedded (a FontFile2 stream, TrueType) under its name.
        let text = String::from_utf8_lossy(&pdf);
        assert!(
            text.contains("FontFile2") && text.contains("DejaVuSans"),
            "no embedded font"
        );
        assert_eq!(encode(svg, FigureFormat::Pdf).expect("converts"), pdf);
        assert_eq!(
            encode(svg, FigureFormat::Svg).expect("as is"),
            svg.as_bytes()
        );
    }
}
