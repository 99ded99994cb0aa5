//! Marks whether the shared CMU salsa recordings are beside the repository, so the tests that
//! need them are reported as ignored (not as passed) where they are absent.

fn main() {
    let dir =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/bvh/cmu-salsa");
    println!("cargo::rustc-check-cfg=cfg(salsa_data)");
    println!("cargo::rerun-if-changed={}", dir.display());
    if dir.is_dir() {
        println!("cargo::rustc-cfg=salsa_data");
    }
}
