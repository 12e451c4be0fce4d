//! Links the binary against the interpreter that `PYO3_PYTHON` names (the project venv's base
//! Python) with an rpath, so the embedded interpreter is that one and not the system's
//! libpython (shared/reference/sumo-notes.md §10a).
fn main() {
    let cfg = pyo3_build_config::get();
    if let Some(dir) = cfg.lib_dir() {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
    println!("cargo:rerun-if-env-changed=PYO3_PYTHON");
    println!("cargo:rerun-if-changed=build.rs");
}
