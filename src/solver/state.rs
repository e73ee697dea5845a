//! The state of a run between load steps: what a converged step commits and a
//! failed one rolls back, and the checkpoint built from it.

use crate::contact::{PlaneValues, MAX_PLANES};
use crate::material::J2State;

use super::finite::MaterialPoint;
use super::measures::StepRecord;
use super::settings::Counters;

/// The committed state: displacements, load parameter, material points and
/// contact multipliers.
#[derive(Debug, Clone)]
pub struct RunState<S = J2State> {
    /// Converged nodal displacements (3 per node, mm).
    pub u: Vec<f64>,
    /// The displacements one converged step earlier (the predictor extrapolates
    /// from them); `None` before the first step.
    pub previous_u: Option<Vec<f64>>,
    /// The load parameter `s` of the converged state (mm, see `solver::loadpath`).
    pub path_parameter: f64,
    /// Every quadrature point's committed state, and the trial state and output
    /// the last assembly wrote.
    pub points: Vec<MaterialPoint<S>>,
    /// Augmented-Lagrangian multipliers, one per contact point and plane slot (MPa).
    pub multipliers: Vec<PlaneValues>,
    /// Every point's deviatoric stress direction at the converged state,
    /// `dev σ / |dev σ|` as `xx, yy, zz, xy, yz, xz` (zero where there is no
    /// deviator): the next step's start direction in the step-error estimate
    /// (`solver::stepper::plastic_step_error`).
    pub flow_directions: Vec<[f64; 6]>,
}

impl<S: Copy + Default> RunState<S> {
    pub fn new(n_dofs: usize, n_points: usize, n_contact_points: usize) -> Self {
        RunState {
            u: vec![0.0; n_dofs],
            previous_u: None,
            path_parameter: 0.0,
            points: vec![MaterialPoint::default(); n_points],
            multipliers: vec![[0.0; MAX_PLANES]; n_contact_points],
            flow_directions: vec![[0.0; 6]; n_points],
        }
    }

    /// Accept a converged step: `u` at load parameter `s`, the trial material
    /// states (those of the last assembly, at `u`) become the committed ones.
    pub fn commit(&mut self, u: Vec<f64>, s: f64) {
        self.previous_u = Some(std::mem::replace(&mut self.u, u));
        self.path_parameter = s;
        for p in &mut self.points {
            p.committed = p.trial;
            p.f_committed = p.f_trial;
        }
    }

    /// Undo a failed (or rejected) attempt: the multipliers it updated go back to
    /// `multipliers` and the trial material states to the committed ones.
    pub fn rollback(&mut self, multipliers: Vec<PlaneValues>) {
        self.multipliers = multipliers;
        for p in &mut self.points {
            p.trial = p.committed;
        }
    }
}

/// Which leg of a run the state belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Leg {
    /// Along the path to its stop criterion or end.
    #[default]
    Loading,
    /// `--unload`: back along the ratio until every punch lets go.
    Unloading,
}

/// Everything a run needs to continue exactly where it stopped after a converged
/// step: restoring it into a fresh simulation of the same inputs and running on
/// gives bit-identical results to a run that never stopped (factorisation reuse
/// never crosses a step, so the factor is not part of the state).
#[derive(Debug, Clone, PartialEq)]
pub struct Checkpoint<S = J2State> {
    pub u: Vec<f64>,
    pub previous_u: Option<Vec<f64>>,
    pub path_parameter: f64,
    /// Committed state of every material point.
    pub committed: Vec<S>,
    pub multipliers: Vec<PlaneValues>,
    /// [`RunState::flow_directions`] (empty from a checkpoint of format 3 or
    /// older: the estimate then starts from zero directions).
    pub flow_directions: Vec<[f64; 6]>,
    pub history: Vec<StepRecord>,
    pub counters: Counters,
    pub step_size: f64,
    /// The last converged increment (dominant strain, negative while unloading).
    pub last_increment: f64,
    pub leg: Leg,
}
