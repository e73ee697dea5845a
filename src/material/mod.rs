//! Constitutive models. Each is a pure function of the deformation (and, for
//! plasticity, the committed state); history lives in the caller's buffers.

pub mod elastic;

pub use elastic::IsotropicElastic;
