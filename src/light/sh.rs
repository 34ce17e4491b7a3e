//! SH toolkit (being written).
