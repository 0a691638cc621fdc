//! Earth model: WGS84 ellipsoid, normal gravity, radii of curvature, LLH <-> ECEF, local frames.
pub mod earth;
pub mod frames;
