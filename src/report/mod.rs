//! Reports: tables (Markdown, CSV, JSON) and SVG line plots.
pub mod svg;
pub mod table;
