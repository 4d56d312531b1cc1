//! How every figure looks: the colours of controllers and of traced iterations,
//! the font (DejaVu Sans compiled in, registered once) and the tick labels.

use std::sync::Once;

use plotters::prelude::*;

use crate::tables::fmt_value;

pub(super) type Rgb = RGBColor;

/// One colour per controller, in the order they ran.
const CONTROLLER_COLORS: [Rgb; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// One colour per traced iteration, in order (first light, last dark).
const ITERATION_COLORS: [Rgb; 8] = [
    RGBColor(230, 159, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(86, 180, 233),
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(120, 94, 240),
    RGBColor(60, 60, 60),
];

pub(super) const FONT: &str = "sans-serif";
pub(super) const GREY: Rgb = RGBColor(110, 110, 110);

pub(super) fn controller_color(i: usize) -> Rgb {
    CONTROLLER_COLORS[i % CONTROLLER_COLORS.len()]
}

pub(super) fn iteration_color(i: usize, n: usize) -> Rgb {
    // The last traced iteration always gets the darkest colour.
    if n > 1 && i + 1 == n {
        ITERATION_COLORS[ITERATION_COLORS.len() - 1]
    } else {
        ITERATION_COLORS[i % (ITERATION_COLORS.len() - 1)]
    }
}

/// Registers the compiled-in font once (PNG text, and text metrics for both).
pub(super) fn fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // DejaVu Sans is a valid TrueType font: registration cannot fail.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
    });
}

/// A tick label: three significant digits, without trailing zeros (10, 0.5, −40).
pub(super) fn tick(v: &f64) -> String {
    let s = fmt_value(*v);
    let s = if s.contains('.') && !s.contains('e') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    };
    if s == "-0" {
        "0".into()
    } else {
        s.replacen('-', "−", 1)
    }
}

pub(super) fn title_font(size: u32) -> TextStyle<'static> {
    (FONT, size).into_font().color(&BLACK)
}
