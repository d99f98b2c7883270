//! Builds the C shim between the plant and MuJoCo against the headers and library of the pinned
//! `mujoco` wheel (`mujoco==4.0.0` in the project's `.venv`, installed by `scripts/setup`).
//!
//! The wheel's folder is `$MEMMO_MUJOCO_DIR` when set, else the `mujoco` package of the
//! workspace's `.venv`, else the one `python3` imports. The library is linked by path with an
//! rpath to its folder, so test binaries and the Python extension find it at run time.

use std::path::{Path, PathBuf};
use std::process::Command;

fn venv_mujoco(root: &Path) -> Option<PathBuf> {
    let lib = root.join(".venv/lib");
    for e in std::fs::read_dir(lib).ok()?.flatten() {
        let d = e.path().join("site-packages/mujoco");
        if d.join("include/mujoco/mujoco.h").is_file() {
            return Some(d);
        }
    }
    None
}

fn python_mujoco() -> Option<PathBuf> {
    let out = Command::new("python3").args(["-c", "import mujoco, os; print(os.path.dirname(mujoco.__file__))"]).output().ok()?;
    if !out.status.success() {
        return None;
    }
    let d = PathBuf::from(String::from_utf8(out.stdout).ok()?.trim());
    d.join("include/mujoco/mujoco.h").is_file().then_some(d)
}

fn main() {
    println!("cargo:rerun-if-changed=csrc/mjshim.c");
    println!("cargo:rerun-if-env-changed=MEMMO_MUJOCO_DIR");
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR"));
    let root = manifest.parent().map(Path::to_path_buf).unwrap_or_else(|| manifest.clone());
    let dir = std::env::var_os("MEMMO_MUJOCO_DIR").map(PathBuf::from).or_else(|| venv_mujoco(&root)).or_else(python_mujoco).unwrap_or_else(|| {
        panic!(
            "memmo-control needs MuJoCo 4.0.0's headers and library: run scripts/setup (it installs mujoco==4.0.0 into .venv), \
                 or set MEMMO_MUJOCO_DIR to an installed `mujoco` Python package folder"
        )
    });
    let lib = std::fs::read_dir(&dir)
        .ok()
        .and_then(|rd| rd.flatten().map(|e| e.path()).find(|p| p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("libmujoco.so"))))
        .unwrap_or_else(|| panic!("no libmujoco.so* in {}", dir.display()));
    println!("cargo:rerun-if-changed={}", lib.display());
    cc::Build::new().file("csrc/mjshim.c").include(dir.join("include")).flag_if_supported("-std=c11").opt_level(2).compile("memmo_mjshim");
    // the wheel ships only the versioned file: link it through an unversioned name in OUT_DIR
    let out = PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    let link = out.join("libmujoco.so");
    let _ = std::fs::remove_file(&link);
    std::os::unix::fs::symlink(&lib, &link).unwrap_or_else(|e| panic!("symlink {}: {e}", link.display()));
    println!("cargo:rustc-link-search=native={}", out.display());
    println!("cargo:rustc-link-lib=dylib=mujoco");
    println!("cargo:rustc-link-arg=-Wl,-rpath,{}", dir.display());
    println!("cargo:dir={}", dir.display());
}
