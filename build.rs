//! Compiles the C++ side of the OpenVDB bridge (cpp/) against Debian's libopenvdb-dev and libnanovdb-dev.

fn main() {
    let header = std::path::Path::new("/usr/include/openvdb/openvdb.h");
    let nanovdb = std::path::Path::new("/usr/include/nanovdb/util/OpenToNanoVDB.h");
    let boost = std::path::Path::new("/usr/include/boost/version.hpp");
    if !header.exists() || !boost.exists() || !nanovdb.exists() {
        eprintln!(
            "\n\ncumulus needs the OpenVDB and Boost headers to build.\n\
             Install them with:  sudo apt-get install -y libopenvdb-dev libboost-dev libnanovdb-dev\n\n"
        );
        panic!("OpenVDB development files not found (libopenvdb-dev, libboost-dev, libnanovdb-dev)");
    }
    cxx_build::bridge("src/vdb.rs")
        .file("cpp/vdb_bridge.cc")
        .std("c++17")
        .flag_if_supported("-Wno-deprecated-declarations")
        // Release builds optimise the bridge fully; the tests' builds at 1,
        // a third less compile time for the glue and templates it
        // instantiates (the library itself is Debian's, optimised).
        .opt_level(if std::env::var("PROFILE").as_deref() == Ok("release") { 2 } else { 1 })
        // OpenVDB's templates make gigabytes of C++ debug info and most of
        // the bridge's compile time; a read that crashes is the sandboxed
        // worker's, reported as an error, not debugged here.
        .debug(false)
        .compile("cumulus_vdb");
    for lib in ["openvdb", "tbb", "Imath-3_1"] {
        println!("cargo:rustc-link-lib={lib}");
    }
    println!("cargo:rerun-if-changed=cpp/vdb_bridge.cc");
    println!("cargo:rerun-if-changed=cpp/vdb_bridge.h");
    println!("cargo:rerun-if-changed=src/vdb.rs");
}
