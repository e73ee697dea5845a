//! Fuzz the MSH 4.1 reader and the mesh checks: any input must be read or rejected
//! with an error, never panic or allocate without bound.
//!
//! Run (nightly toolchain with cargo-fuzz): `cargo fuzz run msh -- -max_len=400000`,
//! seeded with `meshes/*.msh`. Build check on stable: `cargo build --manifest-path
//! fuzz/Cargo.toml`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = triaxfem::mesh::Mesh::from_bytes(data, std::path::Path::new("fuzz.msh"), 1.0);
});
