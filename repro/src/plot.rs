//! Plotting set-up shared with the run report: the font plotters draws text with.

pub use rtcd_report::font::ensure_font;
