//! Pure control core.
