//! Rigid frictionless punches (issue 4; not yet implemented).
