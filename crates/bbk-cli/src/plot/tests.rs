use super::*;

/// The text of every `<text>` element with its x coordinate (plotters puts the text on a line of its
/// own between the tags).
fn texts(svg: &str) -> Vec<(f64, String)> {
    svg.split("<text")
        .skip(1)
        .map(|element| {
            let x = element
                .split_once("x=\"")
                .and_then(|(_, rest)| rest.split_once('"'))
                .and_then(|(x, _)| x.parse().ok())
                .expect("a text element has an x");
            let body = element
                .split_once('>')
                .and_then(|(_, rest)| rest.split_once("</text>"))
                .map(|(body, _)| body.trim().to_string())
                .expect("a text element has a body");
            (x, body)
        })
        .collect()
}

fn has_text(svg: &str, text: &str) -> bool {
    texts(svg).iter().any(|(_, t)| t == text)
}

/// Every x coordinate of the `points` of the SVG's `<polygon>` elements (the bands).
fn polygon_xs(svg: &str) -> Vec<f64> {
    svg.split("<polygon")
        .skip(1)
        .flat_map(|element| {
            let points = element
                .split_once("points=\"")
                .and_then(|(_, rest)| rest.split_once('"'))
                .map(|(points, _)| points.to_string())
                .expect("a polygon has points");
            points
                .split_whitespace()
                .map(|p| {
                    p.split(',')
                        .next()
                        .and_then(|x| x.parse().ok())
                        .expect("x,y")
                })
                .collect::<Vec<f64>>()
        })
        .collect()
}

/// A number printed on the figure, read back (with the minus sign U+2212).
fn number(text: &str) -> Option<f64> {
    text.replace('\u{2212}', "-").parse().ok()
}

fn series(mean: &[f64], half_width: f64) -> Series {
    Series {
        mean: mean.to_vec(),
        low: mean.iter().map(|m| m - half_width).collect(),
        high: mean.iter().map(|m| m + half_width).collect(),
    }
}

fn figure<'a>(methods: &[&'a str], range: (f64, f64), half_width: f64) -> Figure<'a> {
    let curves = methods
        .iter()
        .enumerate()
        .map(|(i, &method)| {
            let mean: Vec<f64> = (0..12).map(|e| -300.0 + 20.0 * (e + i) as f64).collect();
            let best: Vec<f64> = mean
                .iter()
                .scan(f64::NEG_INFINITY, |b, &m| {
                    *b = b.max(m);
                    Some(*b)
                })
                .collect();
            Curve {
                method,
                executed: series(&mean, half_width),
                best: series(&best, half_width),
            }
        })
        .collect();
    Figure {
        env: "mountain-car",
        runs: 3,
        return_range: range,
        curves,
    }
}

#[test]
fn a_band_beyond_the_range_is_clipped_and_one_within_it_is_untouched() {
    let range = (-500.0, 99.0);
    let clipped = clip_band(-2000.0, 400.0, range).expect("known");
    assert_eq!(clipped.0.to_bits(), (-500.0_f64).to_bits());
    assert_eq!(clipped.1.to_bits(), 99.0_f64.to_bits());
    let inside = clip_band(-120.5, -80.25, range).expect("known");
    assert_eq!(inside.0.to_bits(), (-120.5_f64).to_bits());
    assert_eq!(inside.1.to_bits(), (-80.25_f64).to_bits());
    let one_side = clip_band(-510.0, -490.0, range).expect("known");
    assert_eq!(one_side.0.to_bits(), (-500.0_f64).to_bits());
    assert_eq!(one_side.1.to_bits(), (-490.0_f64).to_bits());
    assert!(clip_band(f64::NAN, f64::NAN, range).is_none());
}

/// The y-axis follows the clipped bands: intervals ±2000 around means near −300 on a domain whose
/// returns lie in [−500, 99] print no tick beyond −500 or 99, and the ticks still reach the range's
/// ends (the clipped bands fill it); means and bands well inside the range set a narrower axis.
#[test]
fn impossible_tails_set_neither_the_bands_nor_the_axis() {
    let range = (-500.0, 99.0);
    let wide = learning_curves_svg(
        &figure(&["behavior", "se"], range, 2000.0),
        FigureSize::default(),
    )
    .expect("draws");
    let ticks: Vec<f64> = texts(&wide)
        .iter()
        .filter(|(_, t)| t.contains('\u{2212}') || t == "0")
        .filter_map(|(_, t)| number(t))
        .collect();
    assert!(!ticks.is_empty());
    assert!(
        ticks.iter().all(|t| (-500.0..=99.0).contains(t)),
        "{ticks:?}"
    );
    assert!(ticks.iter().any(|&t| t <= -400.0), "{ticks:?}");
    let narrow = learning_curves_svg(
        &figure(&["behavior", "se"], range, 5.0),
        FigureSize::default(),
    )
    .expect("draws");
    let ticks: Vec<f64> = texts(&narrow)
        .iter()
        .filter(|(_, t)| t.contains('\u{2212}'))
        .filter_map(|(_, t)| number(t))
        .collect();
    assert!(ticks.iter().all(|&t| t >= -320.0), "{ticks:?}");
}

#[test]
fn the_figure_has_both_panels_axis_labels_and_every_method_in_the_legend_right_of_the_data() {
    let methods = [
        "behavior",
        "se",
        "matern",
        "se-ard",
        "random",
        "cma-es",
        "q-learning",
        "lspi",
        "botorch",
        "peer",
    ];
    let svg = learning_curves_svg(
        &figure(&methods, (-500.0, 99.0), 30.0),
        FigureSize::default(),
    )
    .expect("draws");
    assert!(svg.starts_with("<svg"), "{}", &svg[..svg.len().min(80)]);
    for text in [
        "(a) executed return per episode",
        "(b) best return so far",
        "episode",
        "return",
        "n = 3 runs",
    ] {
        assert!(has_text(&svg, text), "no text `{text}`");
    }
    assert!(svg.contains("over 3 runs"));
    // Two bands per method, one in each panel.
    assert_eq!(
        svg.matches("<polygon").count() - markers_drawn_as_polygons(&svg),
        20
    );
    let right_of_data = polygon_xs(&band_elements(&svg))
        .into_iter()
        .fold(0.0, f64::max);
    let all = texts(&svg);
    for (i, method) in methods.iter().enumerate() {
        let (x, _) = all
            .iter()
            .find(|(_, t)| t == method)
            .unwrap_or_else(|| panic!("{method} is not in the legend"));
        assert!(
            *x > right_of_data,
            "{method}'s legend entry at x {x} is over the data"
        );
        // Its colour is on the figure.
        let style::MethodStyle { colour, .. } = style::method_style(i);
        let hex = format!("#{:02X}{:02X}{:02X}", colour.0, colour.1, colour.2);
        assert!(svg.contains(&hex), "{method}: no {hex} in the figure");
    }
    // Episode ticks are whole numbers and no tick prints a needless ".0".
    assert!(
        all.iter().all(|(_, t)| !t.ends_with(".0")),
        "a tick reads N.0"
    );
}

/// The markers that are polygons (filled triangles; hollow shapes are polygon plus outline): their
/// fill is the full colour or white, never the band's translucent fill.
fn markers_drawn_as_polygons(svg: &str) -> usize {
    svg.split("<polygon")
        .skip(1)
        .filter(|e| !e.contains("opacity=\"0.07\""))
        .count()
}

/// The band polygons alone, as SVG text.
fn band_elements(svg: &str) -> String {
    svg.split("<polygon")
        .skip(1)
        .filter(|e| e.contains("opacity=\"0.07\""))
        .map(|e| format!("<polygon{e}"))
        .collect()
}

#[test]
fn the_same_curves_give_the_same_bytes_in_every_format() {
    let dir = std::env::temp_dir().join(format!("bbk-figures-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temporary directory");
    let small = FigureSize {
        width: 480,
        height: 360,
    };
    let f = figure(&["behavior", "se", "matern"], (-500.0, 99.0), 40.0);
    let formats = FigureFormat::ALL;
    let names = write_figures(&dir, &f, &formats, small).expect("writes");
    assert_eq!(
        names,
        ["mountain-car.svg", "mountain-car.png", "mountain-car.pdf"]
    );
    let first: Vec<Vec<u8>> = names
        .iter()
        .map(|n| std::fs::read(dir.join(n)).expect("written"))
        .collect();
    // Again, from a figure built anew (another allocation, another order of nothing).
    let again = figure(&["behavior", "se", "matern"], (-500.0, 99.0), 40.0);
    write_figures(&dir, &again, &formats, small).expect("writes");
    for (name, bytes) in names.iter().zip(&first) {
        assert!(
            *bytes == std::fs::read(dir.join(name)).expect("written"),
            "{name} changed"
        );
    }
    assert!(first[0].starts_with(b"<svg") && first[2].starts_with(b"%PDF-"));
    assert!(String::from_utf8_lossy(&first[0]).contains("width=\"480\""));
    // A different figure is different bytes (the comparison above can fail).
    let other = figure(&["behavior", "se"], (-500.0, 99.0), 40.0);
    write_figures(&dir, &other, &formats, small).expect("writes");
    for (name, bytes) in names.iter().zip(&first) {
        assert!(
            *bytes != std::fs::read(dir.join(name)).expect("written"),
            "{name}"
        );
    }
    std::fs::remove_dir_all(&dir).expect("clean up");
}

/// Two methods with identical curves: both are drawn, in different dash patterns with markers at
/// different episodes, so the second does not hide the first.
#[test]
fn identical_curves_both_show() {
    let mut f = figure(&["behavior", "se"], (-500.0, 99.0), 10.0);
    f.curves[1].executed = f.curves[0].executed.clone();
    f.curves[1].best = f.curves[0].best.clone();
    let svg = learning_curves_svg(&f, FigureSize::default()).expect("draws");
    let first = style::method_style(0);
    let second = style::method_style(1);
    assert!(first.dash.len() != second.dash.len() && first.marker != second.marker);
    let hex = |c: RGBColor| format!("stroke=\"#{:02X}{:02X}{:02X}\"", c.0, c.1, c.2);
    // The second method's line is dashed: many short pieces, so the first shows between them.
    let pieces = svg
        .matches(&format!(
            "<polyline fill=\"none\" opacity=\"1\" {}",
            hex(second.colour)
        ))
        .count();
    assert!(pieces > 40, "{pieces} pieces of the dashed line");
    assert!(svg.contains(&hex(first.colour)));
}

#[test]
fn one_run_draws_lines_without_bands() {
    let mut f = figure(&["behavior"], (-500.0, 99.0), f64::NAN);
    f.runs = 1;
    let svg = learning_curves_svg(&f, FigureSize::default()).expect("draws");
    assert_eq!(band_elements(&svg), "");
    assert!(has_text(&svg, "n = 1 run") && svg.contains("one run"));
}
