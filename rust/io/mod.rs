//! Text output that would dominate a run if done in Python (a 672,000-row `.nav` file).
pub mod table;
