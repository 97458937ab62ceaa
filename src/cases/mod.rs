//! Validation cases shared by the tests (which assert their figures) and `cargo xtask validate`
//! (which reports them in docs/validation.md). Each states its reference.

#[cfg(feature = "thermal")]
pub mod thermal;
