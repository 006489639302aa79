//! `sweep`: the gustsweep command line. Thin: parse, run, map errors to exit codes
//! (0 success, 1 runtime failure, 2 bad input).

fn main() {
    quiet_vulkan_device_select();
    std::process::exit(gustsweep::cli::main_with_args(std::env::args_os()));
}

/// Mesa's implicit Vulkan layer `VK_LAYER_MESA_device_select` asks libwayland for the display's GPU
/// while wgpu enumerates adapters; with `XDG_RUNTIME_DIR` unset (containers, CI, ssh sessions)
/// libwayland then prints "error: XDG_RUNTIME_DIR is invalid or not set in the environment." on
/// every run, though nothing is wrong (issue 12). gustsweep ranks the adapters itself and shows no
/// window, so the layer has nothing to add: it is switched off (`NODEVICE_SELECT=1`, read by the
/// layer) in exactly that situation, unless the user set the variable. Done first, before any thread
/// exists, so changing the environment races with nothing.
fn quiet_vulkan_device_select() {
    if std::env::var_os("XDG_RUNTIME_DIR").is_none()
        && std::env::var_os("NODEVICE_SELECT").is_none()
    {
        std::env::set_var("NODEVICE_SELECT", "1");
    }
}
