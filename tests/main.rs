//! The integration tests, built as one binary: each file used to be a test
//! binary of its own, and linking the crate and its dependencies 28 times
//! was most of the suite's build. `cargo test` runs everything (the README's
//! command, and CI's). The tests are in two groups:
//!
//! - `fast/`: every command, file format and stage on small inputs, against
//!   real OpenVDB, python3-openvdb and `vdb_print` – about a minute after a
//!   build: `cargo test -- --skip slow::`;
//! - `slow/`: the accuracy table, the slab references, headless Blender, the
//!   private Slurm cluster, the fuzz campaign and the kill test:
//!   `cargo test slow::`.
//!
//! Helpers shared by both (and by `benches/`) stay where they were:
//! `common/`, the fuzz harness in `fuzz/` and the Slurm cluster in `slurm/`.

mod common;

#[path = "fuzz/campaign.rs"]
mod campaign;
#[path = "fuzz/exact.rs"]
mod exact;
#[path = "fuzz/harness.rs"]
mod harness;
#[path = "fuzz/mutate.rs"]
mod mutate;
#[path = "fuzz/scenes.rs"]
mod scenes;
#[path = "slurm/mod.rs"]
mod slurm;

mod fast {
    mod bad_input;
    mod compare;
    mod convert;
    mod foreign_files;
    mod formats_numpy;
    mod gltf_scene;
    mod hard_cases;
    mod hostile_scenes;
    mod layout;
    mod light;
    mod light_command;
    mod light_converged;
    mod light_hostile;
    mod light_sparse;
    mod plan;
    mod quick_start;
    mod render;
    mod render_command;
    mod render_depth;
    mod shape;
    mod simulate;
    mod units;
    mod vdb_roundtrip;
}

mod slow {
    mod accuracy;
    mod blender;
    mod farm;
    mod fuzz;
    mod kill;
    mod slab;
}
