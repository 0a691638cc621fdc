//! The Python face of the core (feature `python`, turned on by maturin): one file per core
//! module, each binding only -- conversion of numpy arrays and typed configurations in, typed
//! results out. `CoreError` becomes the matching `givnav.GivnavError` subclass, and a panic
//! inside any call is caught and raised as `NumericalError` naming the call, never crossing
//! into the interpreter.

mod convert;
mod geodesy;
mod gins;
mod tools;
mod vision;
mod visual;

use pyo3::prelude::*;

pub use convert::{ConfigError, DataError, FormatError, GivnavError, NumericalError};

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("GivnavError", py.get_type::<GivnavError>())?;
    m.add("FormatError", py.get_type::<FormatError>())?;
    m.add("ConfigError", py.get_type::<ConfigError>())?;
    m.add("DataError", py.get_type::<DataError>())?;
    m.add("NumericalError", py.get_type::<NumericalError>())?;
    geodesy::register(m)?;
    gins::register(m)?;
    tools::register(m)?;
    vision::register(m)?;
    visual::register(m)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
