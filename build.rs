//! Links the binary against the interpreter that `PYO3_PYTHON` names (the project venv's base
//! Python) with an rpath, so the embedded interpreter is that one and not the system's
//! libpython (shared/reference/sumo-notes.md §10a). With the `sumo-cpp` feature it also
//! compiles the C shim over SUMO's C++ API from the venv's eclipse-sumo wheel (§10b).
fn main() {
    let cfg = pyo3_build_config::get();
    if let Some(dir) = cfg.lib_dir() {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
    println!("cargo:rerun-if-env-changed=PYO3_PYTHON");
    println!("cargo:rerun-if-changed=build.rs");
    #[cfg(feature = "sumo-cpp")]
    build_shim();
}

/// SUMO's home in the project venv (or `SUMO_HOME`).
#[cfg(feature = "sumo-cpp")]
fn sumo_home() -> std::path::PathBuf {
    println!("cargo:rerun-if-env-changed=SUMO_HOME");
    if let Some(h) = std::env::var_os("SUMO_HOME") {
        return h.into();
    }
    let root = std::path::PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR").unwrap());
    let lib = root.join(".venv/lib");
    let found = std::fs::read_dir(&lib).ok().and_then(|d| {
        d.flatten()
            .map(|e| e.path().join("site-packages/sumo"))
            .find(|p| p.join("include/libsumo/libsumo.h").exists())
    });
    found.unwrap_or_else(|| {
        panic!(
            "feature sumo-cpp: SUMO is not installed in {}: run scripts/setup-sumo.sh",
            lib.display()
        )
    })
}

#[cfg(feature = "sumo-cpp")]
fn build_shim() {
    let home = sumo_home();
    println!("cargo:rerun-if-changed=src/world/sumo/shim.cpp");
    cc::Build::new()
        .cpp(true)
        .std("c++17")
        .include(home.join("include"))
        .file("src/world/sumo/shim.cpp")
        .warnings(false)
        .compile("safeturn_sumo_shim");
    let lib = home.join("lib64");
    println!("cargo:rustc-link-search=native={}", lib.display());
    println!("cargo:rustc-link-lib=dylib=sumocpp");
    println!("cargo:rustc-link-arg=-Wl,-rpath,{}", lib.display());
}
