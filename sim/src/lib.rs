//! The simulator: it plays the robots (the paper's Player/Pioneer layer) over the same services a
//! robot driver would use, so that the nodes cannot tell it from hardware.

pub mod laser;
pub mod person;
pub mod process;
pub mod robot;
pub mod world;

pub use world::SimWorld;
