//! The names of the grids cumulus writes and reads, one place for every
//! stage, command and test (docs/conventions.md, "Grid names"). The lit
//! grids' own names (`sh_*`, `sun_transmittance`) are the lit-grid
//! format's, in `light/lit_grid.rs`.

/// σt in 1/world unit: the cloud every stage reads.
pub const DENSITY: &str = "density";
/// The wind in world units per second.
pub const VELOCITY: &str = "velocity";
/// Water vapour, g/kg.
pub const VAPOR: &str = "vapor";
/// The lattice's temperature, K.
pub const TEMPERATURE: &str = "temperature";
