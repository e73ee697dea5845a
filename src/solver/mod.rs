//! From mesh to solution: geometry cache, DOFs, assembly, the faer seam, solvers.

pub mod assembly;
pub mod dofs;
pub mod elastic;
pub mod finite;
pub mod geometry;
pub mod krylov;
pub mod linear;
pub mod ordering;
pub mod stepper;
