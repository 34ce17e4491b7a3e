//! cumulus: volumetric clouds for DCC tools.
//!
//! The modules follow the pipeline (scene → plan → simulate → light →
//! render → export); the conventions they share (axes, units, grid names,
//! the SH basis, stability bounds) are in `docs/conventions.md`.
//!
//! - [`cli`]: the command line, one file per command;
//! - [`scene`]: scene files (TOML) as data, their validation and the built-in default scene;
//! - [`plan`]: which stages and effects the scene's outputs need, and why the rest are skipped;
//! - [`pipeline`]: `cumulus run`, the planned stages in order;
//! - [`simulate`]: the Coupled Map Lattice that grows clouds (section 4), one operator per file;
//! - [`detail`]: billows and wisps finer than the lattice, added to the density before it is lit;
//! - [`light`]: per-voxel incident light as spherical harmonics (section 5), and the
//!   lit-grid format that carries it (`light::lit_grid`);
//! - [`render`]: the previews: Fourier volume rendering (section 6) and a ray-marched reference;
//! - [`gltf`]: reading glTF: axes, the node walk, and a scene's `[gltf]` shot (camera, sun);
//! - [`grid`]: dense grids, the in-memory form of every volume, named grids with metadata,
//!   and other tools' axes and units (`grid::frame`, docs/engines.md);
//! - [`vdb`]: the OpenVDB bridge, the only module touching C++ (`cpp/`); it reads
//!   untrusted files in worker processes under resource limits;
//! - [`export`]: every file written of a scene's products: its `.vdb` and NanoVDB outputs, the
//!   glTF scene, raw f32 (with a sidecar) and NumPy `.npy` for `cumulus convert`, and the
//!   light packed for engines (`cumulus pack`);
//! - [`shape`]: `cumulus shape`, measures of how cumulus-like a `.vdb`'s clouds are;
//! - [`accuracy`]: `cumulus accuracy`, what accuracy costs in time: a sweep of every knob and its page;
//! - [`compare`]: `cumulus compare`, the preview beside Cycles renders of the same scene;
//! - [`convert`]: `cumulus convert`, between `.vdb`, raw and `.npy`, and to NanoVDB;
//! - [`units`]: a scene's work split into units (clouds, library variants, frames) that run anywhere;
//! - [`farm`]: `cumulus farm`, the units as Slurm job arrays, and the check of their outputs;
//! - [`rng`]: the one seeded random generator (SplitMix64); [`noise`] the
//!   seeded value, gradient and cellular noise of the simulation and the detail;
//! - [`messages`]: error lines fit to print (long values cut, large numbers scientific);
//! - [`output`]: atomic writes, a run's files committed together, stale temporaries swept;
//! - [`progress`]: progress bars, on terminals only.

pub mod accuracy;
pub mod cli;
pub mod compare;
pub mod convert;
pub mod detail;
pub mod export;
pub mod farm;
pub mod gltf;
pub mod grid;
pub mod light;
pub mod lit_file;
pub mod messages;
pub mod noise;
pub mod output;
pub mod pipeline;
pub mod plan;
pub mod progress;
pub mod render;
pub mod rng;
pub mod scene;
pub mod shape;
pub mod simulate;
pub mod units;
pub mod vdb;
