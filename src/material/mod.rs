//! Constitutive models. Each is a pure function of the deformation and the
//! committed state; history lives in the caller's buffers.

pub mod driver;
pub mod elastic;
pub mod hardening;
pub mod j2;

pub use elastic::IsotropicElastic;
pub use hardening::Hardening;
pub use j2::{J2Hencky, MaterialFailure, PointState};
