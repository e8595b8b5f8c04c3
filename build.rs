//! The `guidance` executable is linked position-dependent on Linux with glibc. As a PIE, its
//! ~66,000 relative relocations were applied at every start: each page of `.data.rel.ro`
//! copied on write and 1.6 MB of relocations read, 4.7 ms to print `--version` against 2.6
//! ms, and ~3 % of a 1M-frame ingest (benches/README.md). The libraries build as usual. The
//! trade: the executable's own image loads at a fixed address (no ASLR for it; the shared
//! libraries it loads keep theirs), acceptable for a tool that reads local files.
fn main() {
    let var = |name| std::env::var(name).unwrap_or_default();
    // Not for a static glibc build, which rustc links as a static PIE.
    let static_crt = var("CARGO_CFG_TARGET_FEATURE")
        .split(',')
        .any(|f| f == "crt-static");
    if var("CARGO_CFG_TARGET_OS") == "linux" && var("CARGO_CFG_TARGET_ENV") == "gnu" && !static_crt
    {
        println!("cargo:rustc-link-arg-bins=-no-pie");
    }
    println!("cargo:rerun-if-changed=build.rs");
}
