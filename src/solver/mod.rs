//! From mesh to solution: geometry cache, DOFs, the sparse layout and assembly,
//! the faer seam (`linear`, the only file that knows faer), the load path, the run
//! state, Newton, the measures, and the stepper that drives them.

pub mod assembly;
pub mod dofs;
pub mod elastic;
pub mod finite;
pub mod geometry;
pub mod krylov;
pub mod linear;
pub mod loadpath;
pub mod measures;
pub mod newton;
pub mod ordering;
pub mod settings;
pub mod sparse;
pub mod state;
pub mod stepper;
pub mod symmetry;
