//! Shared plotting set-up: the font that plotters' ab_glyph backend draws text with.
//!
//! plotters is built without font-kit (no system font libraries at build time); text is drawn
//! with a TrueType font registered once at run time from the Debian package fonts-dejavu-core.

use std::sync::OnceLock;

use crate::error::FontError;

/// Where the font is looked for, first found wins.
const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

static FONT: OnceLock<Result<(), FontError>> = OnceLock::new();

/// Registers the "sans-serif" font for plotters (once per process). Returns a one-line error
/// naming what is missing when no font file is found. Call it before drawing any chart.
pub fn ensure_font() -> Result<(), FontError> {
    FONT.get_or_init(register_first_font).clone()
}

fn register_first_font() -> Result<(), FontError> {
    for path in FONT_PATHS {
        if let Ok(bytes) = std::fs::read(path) {
            let font: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            return plotters::style::register_font(
                "sans-serif",
                plotters::style::FontStyle::Normal,
                font,
            )
            .map_err(|_| FontError::NotTrueType { path });
        }
    }
    Err(FontError::Missing {
        searched: FONT_PATHS,
    })
}
