//! The engine backends of this machine, for the tests that check a behaviour on each.

use gustsweep::engine::{select_backend, Backend, BackendChoice, Precision};

/// The backends of this machine: (name, backend, precision).
pub fn backends() -> Vec<(&'static str, Backend, Precision)> {
    let mut v = vec![
        ("cpu f64", Backend::Cpu, Precision::F64),
        ("cpu f32", Backend::Cpu, Precision::F32),
    ];
    match select_backend(BackendChoice::Gpu, true) {
        Ok(g) => v.push(("gpu", g, Precision::F32)),
        Err(e) => {
            if let Some(why) = gpu_required() {
                panic!("{why}, but the GPU backend is unavailable: {e}");
            }
            eprintln!("GPU backend not checked: {e}");
        }
    }
    v
}

/// Why this machine must run the GPU tests, if it must: `GUSTSWEEP_REQUIRE_GPU=1` (CI sets it), or
/// Mesa's software Vulkan driver and the Vulkan loader are installed. Then a missing GPU backend is
/// a fault of the build or the driver setup, not a machine without a GPU, and a test that skipped
/// the shaders would hide it.
pub fn gpu_required() -> Option<String> {
    if std::env::var("GUSTSWEEP_REQUIRE_GPU").is_ok_and(|x| x == "1") {
        return Some("GUSTSWEEP_REQUIRE_GPU=1".into());
    }
    let icd = std::fs::read_dir("/usr/share/vulkan/icd.d")
        .into_iter()
        .flatten()
        .flatten()
        .find(|e| e.file_name().to_string_lossy().starts_with("lvp_icd"))?;
    let loader = [
        "/usr/lib/x86_64-linux-gnu/libvulkan.so.1",
        "/usr/lib/aarch64-linux-gnu/libvulkan.so.1",
        "/usr/lib64/libvulkan.so.1",
        "/usr/lib/libvulkan.so.1",
    ]
    .into_iter()
    .find(|p| std::path::Path::new(p).exists())?;
    Some(format!(
        "the software Vulkan driver ({}) and loader ({loader}) are installed",
        icd.path().display()
    ))
}
