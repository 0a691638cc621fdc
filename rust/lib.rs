//! givnav core: INS mechanization, the adaptive GNSS/INS and visual filters, Gauss-Newton PnP,
//! geodesy and rotations. This file only declares the modules; `bindings` is the Python face
//! (feature `python`, turned on by maturin), so `cargo test` runs the numerics without libpython.

// `!(x > y)` is how the core rejects NaN along with the values out of range; clippy's
// preferred `partial_cmp` form would hide that intent
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod error;
pub mod filter;
pub mod geodesy;
pub mod ins;
pub mod io;
pub mod parallel;
pub mod rotation;
pub mod vision;

#[cfg(feature = "python")]
mod bindings;
