//! Ctrl-C and SIGTERM ask the watch to close cleanly: a flag the loop reads, set by the
//! signal (a handler does nothing else, as a signal handler may).

use std::sync::atomic::{AtomicBool, Ordering};

static STOP: AtomicBool = AtomicBool::new(false);

/// Whether a stop was asked for.
pub fn requested() -> bool {
    STOP.load(Ordering::Relaxed)
}

#[cfg(unix)]
extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::Relaxed);
}

/// Installs the handlers: SIGINT and SIGTERM on Unix, the console's Ctrl-C and close events on
/// Windows.
pub fn install() {
    #[cfg(unix)]
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        let handler = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
        libc::signal(libc::SIGINT, handler);
        libc::signal(libc::SIGTERM, handler);
    }
    #[cfg(windows)]
    {
        unsafe extern "system" fn on_console(_: u32) -> windows_sys::core::BOOL {
            STOP.store(true, Ordering::Relaxed);
            1
        }
        // SAFETY: the handler only stores to an atomic.
        unsafe {
            windows_sys::Win32::System::Console::SetConsoleCtrlHandler(Some(on_console), 1);
        }
    }
}
