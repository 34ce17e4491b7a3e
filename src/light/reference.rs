//! Monte Carlo reference (being written).
