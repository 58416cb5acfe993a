//! How the figures tell methods apart and print numbers: a colour-blind-safe palette, dash patterns
//! and markers that cycle with coprime periods, and tick labels without needless decimals.

use plotters::style::RGBColor;

/// Okabe & Ito's colour-blind-safe palette ("Color Universal Design", Okabe M. and Ito K., 2008,
/// <https://jfly.uni-koeln.de/color/>; also Wong B., "Points of view: Color blindness", Nature Methods
/// 8, 441, 2011), without its yellow (#F0E442), which is too faint on white for thin lines. Ordered so
/// that the first two methods (usually the two being compared) are blue and vermillion, the pair
/// furthest apart for every kind of colour blindness.
pub const PALETTE: [RGBColor; 7] = [
    RGBColor(0x00, 0x72, 0xB2), // blue
    RGBColor(0xD5, 0x5E, 0x00), // vermillion
    RGBColor(0x00, 0x9E, 0x73), // bluish green
    RGBColor(0xCC, 0x79, 0xA7), // reddish purple
    RGBColor(0xE6, 0x9F, 0x00), // orange
    RGBColor(0x56, 0xB4, 0xE9), // sky blue
    RGBColor(0x00, 0x00, 0x00), // black
];

/// Dash patterns (on, off, on, off, … in pixels of a 960 × 720 figure): solid, dashed, dotted,
/// dash-dot, dash-dot-dot. Two identical curves with different patterns both show through each
/// other's gaps.
pub const DASHES: [&[f64]; 5] = [
    &[],
    &[10.0, 5.0],
    &[2.5, 4.0],
    &[10.0, 4.0, 2.5, 4.0],
    &[10.0, 3.5, 2.5, 3.5, 2.5, 3.5],
];

/// Marker shapes, drawn every few episodes; filled and hollow ones alternate, so that they differ in
/// greyscale too.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Marker {
    /// A filled circle.
    Circle,
    /// A hollow square.
    Square,
    /// A filled triangle, point up.
    TriangleUp,
    /// A hollow diamond.
    Diamond,
    /// A diagonal cross.
    Cross,
    /// A hollow triangle, point down.
    TriangleDown,
}

/// The markers in the order methods get them.
pub const MARKERS: [Marker; 6] = [
    Marker::Circle,
    Marker::Square,
    Marker::TriangleUp,
    Marker::Diamond,
    Marker::Cross,
    Marker::TriangleDown,
];

/// How one method is drawn.
#[derive(Debug, Clone, Copy)]
pub struct MethodStyle {
    /// Line, marker and band colour.
    pub colour: RGBColor,
    /// The dash pattern of its lines ([`DASHES`]).
    pub dash: &'static [f64],
    /// Its marker.
    pub marker: Marker,
}

/// The style of the `index`-th method (from 0): colour, dash pattern and marker cycle with periods
/// 7, 5 and 6, which are pairwise coprime, so no two of the first 7 · 5 · 6 = 210 methods look the same,
/// no two of the first 35 share colour and dash, and no two of the first 30 share dash and marker
/// (what is left in greyscale).
pub fn method_style(index: usize) -> MethodStyle {
    MethodStyle {
        colour: PALETTE[index % PALETTE.len()],
        dash: DASHES[index % DASHES.len()],
        marker: MARKERS[index % MARKERS.len()],
    }
}

/// A tick label: the fewest decimals (up to 6) that print `value` exactly up to rounding noise, so
/// that 2000 prints as "2000" and 0.25 as "0.25"; a true minus sign (U+2212), and no "−0".
pub fn tick_label(value: f64) -> String {
    let tolerance = 1e-9 * value.abs().max(1.0);
    let text = (0..=6)
        .map(|decimals| format!("{value:.decimals$}"))
        .find(|text| {
            text.parse::<f64>()
                .is_ok_and(|v| (v - value).abs() <= tolerance)
        })
        .unwrap_or_else(|| format!("{value}"));
    if text.parse::<f64>().is_ok_and(|v| v == 0.0) {
        return "0".to_string();
    }
    text.replacen('-', "\u{2212}", 1)
}

/// Splits the polyline `points` (pixels) into the visible pieces of the dash `pattern` scaled by
/// `scale`, the pattern running on across the polyline's corners. An empty pattern is a solid line.
pub fn dash_polyline(points: &[(f64, f64)], pattern: &[f64], scale: f64) -> Vec<Vec<(f64, f64)>> {
    if pattern.is_empty() || points.len() < 2 {
        return vec![points.to_vec()];
    }
    let length = |k: usize| (pattern[k % pattern.len()] * scale).max(0.5);
    let mut pieces = Vec::new();
    // Dash k is drawn when k is even; `left` is what remains of it.
    let (mut k, mut left) = (0, length(0));
    let mut current = vec![points[0]];
    for pair in points.windows(2) {
        let (mut a, b) = (pair[0], pair[1]);
        let mut distance = (b.0 - a.0).hypot(b.1 - a.1);
        while distance > left {
            let t = left / distance;
            a = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
            distance -= left;
            if k % 2 == 0 {
                current.push(a);
                pieces.push(std::mem::take(&mut current));
            } else {
                current = vec![a];
            }
            k += 1;
            left = length(k);
        }
        left -= distance;
        if k % 2 == 0 {
            current.push(b);
        }
    }
    if k % 2 == 0 && current.len() > 1 {
        pieces.push(current);
    }
    pieces
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;

    #[test]
    fn ten_methods_differ_in_colour_and_dash_and_in_dash_and_marker() {
        let styles: Vec<MethodStyle> = (0..10).map(method_style).collect();
        let colour_dash: HashSet<_> = styles
            .iter()
            .map(|s| {
                (
                    s.colour,
                    s.dash.iter().map(|d| d.to_bits()).collect::<Vec<_>>(),
                )
            })
            .collect();
        let dash_marker: HashSet<_> = styles
            .iter()
            .map(|s| {
                (
                    s.dash.iter().map(|d| d.to_bits()).collect::<Vec<_>>(),
                    s.marker,
                )
            })
            .collect();
        assert_eq!(colour_dash.len(), 10);
        assert_eq!(dash_marker.len(), 10);
        // The first five differ in dash alone and the first six in marker alone: greyscale prints.
        let dashes: HashSet<Vec<u64>> = styles[..5]
            .iter()
            .map(|s| s.dash.iter().map(|d| d.to_bits()).collect())
            .collect();
        assert_eq!(dashes.len(), 5);
        let markers: HashSet<Marker> = styles[..6].iter().map(|s| s.marker).collect();
        assert_eq!(markers.len(), 6);
    }

    #[test]
    fn the_palette_has_no_colour_twice_and_none_too_pale_for_white_paper() {
        let colours: HashSet<_> = PALETTE.iter().collect();
        assert_eq!(colours.len(), PALETTE.len());
        for RGBColor(r, g, b) in PALETTE {
            // Relative luminance (sRGB, Rec. 709 weights): Okabe–Ito's yellow is 0.78 and left out.
            let lin = |c: u8| {
                let c = f64::from(c) / 255.0;
                if c <= 0.04045 {
                    c / 12.92
                } else {
                    ((c + 0.055) / 1.055).powf(2.4)
                }
            };
            let luminance = 0.2126 * lin(r) + 0.7152 * lin(g) + 0.0722 * lin(b);
            assert!(luminance < 0.5, "#{r:02X}{g:02X}{b:02X}: {luminance}");
        }
    }

    #[test]
    fn integers_print_without_decimals_and_negatives_with_a_minus_sign() {
        assert_eq!(tick_label(2000.0), "2000");
        assert_eq!(tick_label(-500.0), "\u{2212}500");
        assert_eq!(tick_label(0.25), "0.25");
        assert_eq!(tick_label(0.1 + 0.2), "0.3");
        assert_eq!(tick_label(-0.0), "0");
        assert_eq!(tick_label(-1e-12), "0");
        assert_eq!(tick_label(-2.5), "\u{2212}2.5");
    }

    /// The pieces equal `expected` to 1e-9 pixels.
    fn same_pieces(pieces: &[Vec<(f64, f64)>], expected: &[&[(f64, f64)]]) -> bool {
        pieces.len() == expected.len()
            && pieces.iter().zip(expected).all(|(p, e)| {
                p.len() == e.len()
                    && p.iter()
                        .zip(e.iter())
                        .all(|(a, b)| (a.0 - b.0).abs() < 1e-9 && (a.1 - b.1).abs() < 1e-9)
            })
    }

    #[test]
    fn dashes_follow_the_pattern_across_corners() {
        // An L of 10 across and 10 down, dashes of 3 on, 2 off: a dash starts every 5 pixels of the
        // path, corner or not; the gap at 8–10 ends exactly on the corner.
        let points = [(0.0, 0.0), (10.0, 0.0), (10.0, 10.0)];
        let pieces = dash_polyline(&points, &[3.0, 2.0], 1.0);
        let expected: [&[(f64, f64)]; 4] = [
            &[(0.0, 0.0), (3.0, 0.0)],
            &[(5.0, 0.0), (8.0, 0.0)],
            &[(10.0, 0.0), (10.0, 3.0)],
            &[(10.0, 5.0), (10.0, 8.0)],
        ];
        assert!(same_pieces(&pieces, &expected), "{pieces:?}");
        // A dash that turns the corner keeps the corner point: 4 on, 1 off.
        let pieces = dash_polyline(&points, &[4.0, 1.0], 1.0);
        assert!(
            same_pieces(
                &pieces[1..3],
                &[&[(5.0, 0.0), (9.0, 0.0)], &[(10.0, 0.0), (10.0, 4.0)]]
            ),
            "{pieces:?}"
        );
        let pieces = dash_polyline(&points, &[2.0, 3.0], 1.0);
        assert!(
            same_pieces(
                &pieces[1..3],
                &[&[(5.0, 0.0), (7.0, 0.0)], &[(10.0, 0.0), (10.0, 2.0)]]
            ),
            "{pieces:?}"
        );
        // Twice the scale: dashes of 6 on, 4 off.
        let pieces = dash_polyline(&points, &[3.0, 2.0], 2.0);
        assert!(
            same_pieces(&pieces[..1], &[&[(0.0, 0.0), (6.0, 0.0)]]),
            "{pieces:?}"
        );
        let pieces = dash_polyline(&points, &[3.0, 1.0], 1.0);
        // 0–3, 4–7, 8–10 and on round the corner to (10, 1).
        assert!(
            same_pieces(&pieces[2..3], &[&[(8.0, 0.0), (10.0, 0.0), (10.0, 1.0)]]),
            "{pieces:?}"
        );
        assert!(same_pieces(&dash_polyline(&points, &[], 1.0), &[&points]));
    }
}
