//! Tells the tests the target and host triples, so that they can compile the C99 codec of `c/`
//! with the `cc` crate at test time (nothing is compiled here: a normal build needs no C
//! compiler).

fn main() {
    for var in ["TARGET", "HOST"] {
        if let Ok(v) = std::env::var(var) {
            println!("cargo:rustc-env=ALC_BUILD_{var}={v}");
        }
    }
    println!("cargo:rerun-if-changed=build.rs");
}
