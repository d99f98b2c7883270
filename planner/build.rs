//! Builds the C++ shim between the planner's mesh collision model and Coal 3 against the headers
//! and library of the pinned `coal` wheel (its `cmeel.prefix`, with the Eigen headers of
//! `cmeel-eigen`; both installed into `.venv` by `scripts/setup`).
//!
//! The shim is a shared object of its own, linked to `libcoal.so` with an rpath to the wheel's
//! library folder and opened with `dlopen` on the first mesh check (`crate::coal`): binaries that
//! never check a mesh do not need Coal at run time, and no dependent crate needs an rpath.
//! The prefix is `$MEMMO_COAL_PREFIX` when set, else the `cmeel.prefix` of the workspace's
//! `.venv`, else the one `python3` imports.

use std::path::{Path, PathBuf};
use std::process::Command;

fn venv_prefix(root: &Path) -> Option<PathBuf> {
    let lib = root.join(".venv/lib");
    std::fs::read_dir(lib).ok()?.flatten().map(|e| e.path().join("site-packages/cmeel.prefix")).find(|d| d.join("include/coal/collision.h").is_file())
}

fn python_prefix() -> Option<PathBuf> {
    let out = Command::new("python3").args(["-c", "import cmeel, sys; print(cmeel.__path__[0])"]).output().ok()?;
    let d = PathBuf::from(String::from_utf8(out.stdout).ok()?.trim()).parent()?.join("cmeel.prefix");
    d.join("include/coal/collision.h").is_file().then_some(d)
}

fn main() {
    println!("cargo:rerun-if-changed=csrc/coalshim.cpp");
    println!("cargo:rerun-if-env-changed=MEMMO_COAL_PREFIX");
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR"));
    let root = manifest.parent().map(Path::to_path_buf).unwrap_or_else(|| manifest.clone());
    let prefix = std::env::var_os("MEMMO_COAL_PREFIX").map(PathBuf::from).or_else(|| venv_prefix(&root)).or_else(python_prefix).unwrap_or_else(|| {
        panic!(
            "memmo-planner needs Coal 3.0.3's headers and library: run scripts/setup (it installs coal==3.0.3 and cmeel-eigen into .venv), \
             or set MEMMO_COAL_PREFIX to a cmeel.prefix folder holding include/coal and lib/libcoal.so"
        )
    });
    let (inc, lib) = (prefix.join("include"), prefix.join("lib"));
    for need in [inc.join("eigen3/Eigen/Core"), lib.join("libcoal.so")] {
        if !need.is_file() {
            panic!("{} is missing: run scripts/setup (coal==3.0.3 and cmeel-eigen in .venv)", need.display());
        }
    }
    println!("cargo:rerun-if-changed={}", lib.join("libcoal.so").display());
    let out = PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    let so = out.join("libmemmo_coalshim.so");
    let cxx = std::env::var("CXX").unwrap_or_else(|_| "c++".into());
    let status = Command::new(&cxx)
        .args(["-std=c++17", "-O2", "-fPIC", "-shared", "-DNDEBUG", "-Wall"])
        .arg(format!("-I{}", inc.display()))
        .arg(format!("-I{}", inc.join("eigen3").display()))
        .arg(manifest.join("csrc/coalshim.cpp"))
        .arg("-o")
        .arg(&so)
        .arg(format!("-L{}", lib.display()))
        .arg("-lcoal")
        .arg(format!("-Wl,-rpath,{}", lib.display()))
        .arg(format!("-Wl,-rpath-link,{}", lib.display()))
        .status()
        .unwrap_or_else(|e| panic!("cannot run the C++ compiler '{cxx}': {e}"));
    if !status.success() {
        panic!("compiling planner/csrc/coalshim.cpp against {} failed", prefix.display());
    }
    println!("cargo:rustc-env=MEMMO_COAL_SHIM={}", so.display());
}
