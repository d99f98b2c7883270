//! The extension links MuJoCo through memmo-control: give it the rpath to the wheel's library
//! folder (memmo-control's build script reports it as DEP_MUJOCO_DIR).

fn main() {
    println!("cargo:rerun-if-env-changed=DEP_MUJOCO_DIR");
    if let Ok(dir) = std::env::var("DEP_MUJOCO_DIR") {
        // an installed wheel: memmo/ beside mujoco/ in site-packages; then the build's own .venv
        println!("cargo:rustc-cdylib-link-arg=-Wl,-rpath,$ORIGIN/../mujoco");
        println!("cargo:rustc-cdylib-link-arg=-Wl,-rpath,{dir}");
    }
}
