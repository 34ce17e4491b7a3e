//! cumulus: volumetric clouds for DCC tools.
//!
//! The crate follows the pipeline of `../shared/DESIGN.md`:
//!
//! - [`grid`]: dense grids, the in-memory form of every volume;
//! - [`vdb`]: the OpenVDB bridge (the only module touching C++);
//! - [`scene`]: scene files (TOML) and the built-in default scene;
//! - [`plan`]: which stages and effects the scene's outputs need;
//! - [`convert`]: `.vdb` ⇄ `.vdb` / raw / `.npy` conversion;
//! - [`info`]: what a `.vdb` file holds, for people and scripts.

pub mod grid;
pub mod vdb;
