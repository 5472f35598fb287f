//! The `asn` executable is linked as a fixed-address (non-PIE) executable: a position-independent one
//! has about 0.9 MB of `.data.rel.ro` that the loader relocates, which makes those pages private to
//! every process. At 100 node processes that was 0.9 MB a node of private memory (PSS 5.1 → 4.1 MB).
//! The cost is that the executable's own code is not placed at a random address (ASLR); its shared
//! libraries still are.
fn main() {
    println!("cargo:rustc-link-arg-bins=-no-pie");
}
