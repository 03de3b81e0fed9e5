//! Rendering of analyses: the `analyze` JSON, PSD plots (PNG and SVG with an
//! embedded font, so no system fonts are needed), and the validation and
//! study reports (HTML that opens offline, Markdown, JSON).
//!
//! Everything here turns numbers into bytes; what to compute lives in
//! `analysis`, and which files to write is decided by the CLI.

pub mod calibration;
pub mod compare;
pub mod drive;
pub mod ensemble;
pub mod json;
pub mod plot;
