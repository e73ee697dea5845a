//! Whole-particle measures of a converged state: the history record and its one
//! table of columns, the symmetry-plane reactions, and the fields of the volume and
//! the contact surface (definitions: docs/theory.md §7).
//!
//! [`COLUMNS`] is the only list of history columns: `history.csv`'s header and
//! rows, the reader of `history.csv` and the checkpoint's record packing are all
//! derived from it, so a new measure is one field of [`StepRecord`] and one row of
//! the table.

use crate::material::j2::von_mises;
use crate::material::Material;

use super::stepper::Simulation;
use crate::contact::{ContactSummary, PlaneValues, MAX_PLANES};
use crate::packing::Packing;

/// Which way the punches move in a step: towards the particle (loading, and
/// reloading) or away from it (unloading). A step is unloading when its punch
/// displacement increment `Δu` points back towards the start, `Δu · u < 0`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Branch {
    #[default]
    Loading,
    Unloading,
}

impl Branch {
    pub fn name(self) -> &'static str {
        match self {
            Branch::Loading => "loading",
            Branch::Unloading => "unloading",
        }
    }

    /// The branch of a step from punch displacements `from` to `to`.
    pub fn of_step(from: [f64; 3], to: [f64; 3]) -> Branch {
        let dot: f64 = (0..3).map(|i| (to[i] - from[i]) * to[i]).sum();
        if dot < 0.0 {
            Branch::Unloading
        } else {
            Branch::Loading
        }
    }
}

/// Whole-particle measures of one converged step (definitions: docs/theory.md §7).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct StepRecord {
    pub step: usize,
    pub displacement: [f64; 3],
    pub strain: [f64; 3],
    pub force: [f64; 3],
    pub area: [f64; 3],
    pub mean_pressure: [f64; 3],
    pub nominal_pressure: [f64; 3],
    pub cell_volume: f64,
    pub relative_density: f64,
    pub volumetric_constraint: f64,
    pub particle_volume: f64,
    pub max_penetration: f64,
    pub newton_iterations: usize,
    /// Largest equivalent plastic strain in the particle.
    pub max_eqps: f64,
    pub branch: Branch,
    /// Contacts of the whole particle that carry force.
    pub coordination: usize,
    /// Normal force of one contact of each plane slot (N, whole contact).
    pub contact_force: PlaneValues,
    /// Current area of one contact of each plane slot (mm², whole contact).
    pub contact_area: PlaneValues,
    /// The step's estimated plastic step error, relative to its plastic increment
    /// (`solver::stepper::plastic_step_error`; what `--step-tol` bounds).
    pub plastic_step_error: f64,
}

/// How a column's values are written in `history.csv`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColumnKind {
    /// A real number, in full precision (`{:?}`, the shortest round-trip form).
    Real,
    /// A count (an integer).
    Count,
    /// The [`Branch`], by name.
    Branch,
}

/// One column of the history: its name (units in the name), how it is written,
/// and how it is read from and stored into a [`StepRecord`] (as an `f64`, exact for
/// counts and the branch code).
#[derive(Clone, Copy)]
pub struct Column {
    pub name: &'static str,
    pub kind: ColumnKind,
    pub get: fn(&StepRecord) -> f64,
    pub set: fn(&mut StepRecord, f64),
    /// Older histories lack it; reading one takes the default (loading, zero).
    pub optional: bool,
    /// The plane slot of a per-contact column: written only for the packings that
    /// use the slot, and not for SC, where they repeat the punch columns.
    pub slot: Option<usize>,
}

macro_rules! count {
    ($name:literal, $field:ident) => {
        Column {
            name: $name,
            kind: ColumnKind::Count,
            get: |r| r.$field as f64,
            set: |r, v| r.$field = v as usize,
            optional: false,
            slot: None,
        }
    };
}

macro_rules! real {
    ($name:literal, $field:ident) => {
        Column {
            name: $name,
            kind: ColumnKind::Real,
            get: |r| r.$field,
            set: |r, v| r.$field = v,
            optional: false,
            slot: None,
        }
    };
    ($name:literal, $field:ident[$i:literal]) => {
        Column {
            name: $name,
            kind: ColumnKind::Real,
            get: |r| r.$field[$i],
            set: |r, v| r.$field[$i] = v,
            optional: false,
            slot: None,
        }
    };
}

/// The three columns of plane slot `$i`: force and area of one contact, and its
/// mean pressure (force / area; read back from the other two).
macro_rules! slot {
    ($i:literal, $force:literal, $area:literal, $pressure:literal) => {
        [
            Column {
                name: $force,
                kind: ColumnKind::Real,
                get: |r| r.contact_force[$i],
                set: |r, v| r.contact_force[$i] = v,
                optional: true,
                slot: Some($i),
            },
            Column {
                name: $area,
                kind: ColumnKind::Real,
                get: |r| r.contact_area[$i],
                set: |r, v| r.contact_area[$i] = v,
                optional: true,
                slot: Some($i),
            },
            Column {
                name: $pressure,
                kind: ColumnKind::Real,
                get: |r| if r.contact_area[$i] > 0.0 { r.contact_force[$i] / r.contact_area[$i] } else { 0.0 },
                set: |_, _| {},
                optional: true,
                slot: Some($i),
            },
        ]
    };
}

/// Per-contact columns of every plane slot, in slot order.
const SLOT_COLUMNS: [[Column; 3]; MAX_PLANES] = [
    slot!(0, "contact_force_100_N", "contact_area_100_mm2", "contact_pressure_100_MPa"),
    slot!(1, "contact_force_010_N", "contact_area_010_mm2", "contact_pressure_010_MPa"),
    slot!(2, "contact_force_001_N", "contact_area_001_mm2", "contact_pressure_001_MPa"),
    slot!(3, "contact_force_111_N", "contact_area_111_mm2", "contact_pressure_111_MPa"),
    slot!(4, "contact_force_011_N", "contact_area_011_mm2", "contact_pressure_011_MPa"),
    slot!(5, "contact_force_101_N", "contact_area_101_mm2", "contact_pressure_101_MPa"),
    slot!(6, "contact_force_110_N", "contact_area_110_mm2", "contact_pressure_110_MPa"),
];

/// The columns of a history before the packing columns (checkpoint format 2's
/// records).
pub const CORE_COLUMNS: usize = 27;

const BASE_COLUMNS: [Column; CORE_COLUMNS + 1] = [
    count!("step", step),
    real!("displacement_x_mm", displacement[0]),
    real!("displacement_y_mm", displacement[1]),
    real!("displacement_z_mm", displacement[2]),
    real!("strain_x", strain[0]),
    real!("strain_y", strain[1]),
    real!("strain_z", strain[2]),
    real!("force_x_N", force[0]),
    real!("force_y_N", force[1]),
    real!("force_z_N", force[2]),
    real!("area_x_mm2", area[0]),
    real!("area_y_mm2", area[1]),
    real!("area_z_mm2", area[2]),
    real!("mean_pressure_x_MPa", mean_pressure[0]),
    real!("mean_pressure_y_MPa", mean_pressure[1]),
    real!("mean_pressure_z_MPa", mean_pressure[2]),
    real!("nominal_pressure_x_MPa", nominal_pressure[0]),
    real!("nominal_pressure_y_MPa", nominal_pressure[1]),
    real!("nominal_pressure_z_MPa", nominal_pressure[2]),
    real!("cell_volume_mm3", cell_volume),
    real!("relative_density", relative_density),
    real!("volumetric_constraint", volumetric_constraint),
    real!("particle_volume_mm3", particle_volume),
    real!("max_penetration_mm", max_penetration),
    count!("newton_iterations", newton_iterations),
    real!("max_eqps", max_eqps),
    Column {
        name: "branch",
        kind: ColumnKind::Branch,
        get: |r| if r.branch == Branch::Unloading { 1.0 } else { 0.0 },
        set: |r, v| r.branch = if v == 1.0 { Branch::Unloading } else { Branch::Loading },
        optional: true,
        slot: None,
    },
    Column {
        name: "coordination_number",
        kind: ColumnKind::Count,
        get: |r| r.coordination as f64,
        set: |r, v| r.coordination = v as usize,
        optional: true,
        slot: None,
    },
];

/// The column after the plane slots' (added with checkpoint format 4, so that
/// the records of format 3 are a prefix of today's).
const STEP_ERROR_COLUMN: Column = Column {
    name: "plastic_step_error",
    kind: ColumnKind::Real,
    get: |r| r.plastic_step_error,
    set: |r, v| r.plastic_step_error = v,
    optional: true,
    slot: None,
};

/// The columns of `history.csv`, in order: the core ones, the coordination
/// number, three per plane slot ([`Column::slot`]), then the plastic step error.
pub const COLUMNS: [Column; CORE_COLUMNS + 2 + 3 * MAX_PLANES] = {
    let mut all = [BASE_COLUMNS[0]; CORE_COLUMNS + 2 + 3 * MAX_PLANES];
    let mut i = 0;
    while i < BASE_COLUMNS.len() {
        all[i] = BASE_COLUMNS[i];
        i += 1;
    }
    let mut k = 0;
    while k < 3 * MAX_PLANES {
        all[BASE_COLUMNS.len() + k] = SLOT_COLUMNS[k / 3][k % 3];
        k += 1;
    }
    all[BASE_COLUMNS.len() + 3 * MAX_PLANES] = STEP_ERROR_COLUMN;
    all
};

impl Column {
    /// Whether `history.csv` of a run in `packing` has this column.
    pub fn written_for(&self, packing: Packing) -> bool {
        self.slot.is_none_or(|slot| packing != Packing::Sc && packing.uses_slot(slot))
    }

    /// The value of record `r` as `history.csv` writes it.
    pub fn format(&self, r: &StepRecord) -> String {
        let v = (self.get)(r);
        match self.kind {
            ColumnKind::Real => format!("{v:?}"),
            ColumnKind::Count => (v as usize).to_string(),
            ColumnKind::Branch => (if v == 1.0 { Branch::Unloading } else { Branch::Loading }).name().to_string(),
        }
    }

    /// The inverse of [`Column::format`]: the stored value of a written one.
    pub fn parse(&self, text: &str) -> Option<f64> {
        match self.kind {
            ColumnKind::Branch => match text {
                "loading" => Some(0.0),
                "unloading" => Some(1.0),
                _ => None,
            },
            _ => text.parse::<f64>().ok().filter(|x| x.is_finite()),
        }
    }
}

impl StepRecord {
    /// Number of values of a record, in the order of [`COLUMNS`].
    pub const LEN: usize = COLUMNS.len();

    /// The values in column order (counts and the branch as exact floats).
    pub fn to_values(&self) -> [f64; Self::LEN] {
        COLUMNS.map(|c| (c.get)(self))
    }

    /// The inverse of [`StepRecord::to_values`]; a shorter `v` (an older
    /// checkpoint's record) leaves the later columns at their defaults.
    pub fn from_values(v: &[f64]) -> Self {
        let mut r = StepRecord::default();
        for (c, &x) in COLUMNS.iter().zip(v) {
            (c.set)(&mut r, x);
        }
        r
    }

    /// The largest punch strain (the dominant punch's).
    pub fn dominant_strain(&self) -> f64 {
        self.strain.iter().cloned().fold(0.0, f64::max)
    }
}

/// Cell averages of the volume fields at a state (Cauchy stress σ, MPa),
/// weighted by the reference volume of the quadrature points.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CellFields {
    /// Von Mises stress `√(3/2 s:s)` of the deviatoric Cauchy stress `s`.
    pub von_mises: f64,
    /// Pressure `−tr σ / 3`, positive in compression.
    pub pressure: f64,
    /// Equivalent plastic strain ε̄p.
    pub eqps: f64,
    /// The Cauchy stress tensor, row-major `[σxx, σxy, σxz, σyx, …]`.
    pub cauchy: [f64; 9],
    /// The largest principal value of the cell-averaged Cauchy stress (tension
    /// positive): where a brittle granule would crack first.
    pub max_principal: f64,
}

impl<M: Material> Simulation<'_, M> {
    /// Measures of the converged state (whole-particle values); the step's
    /// plastic step error is the solver's, recorded as given.
    pub fn record(
        &self,
        step: usize,
        summary: &ContactSummary,
        newton_iterations: usize,
        branch: Branch,
        plastic_step_error: f64,
    ) -> StepRecord {
        let r = self.radius();
        let disp = self.punch_displacements(self.state.path_parameter);
        let strain = disp.map(|d| d / r);
        let delta = disp.map(|d| 2.0 * d);
        let force = summary.whole_particle_force();
        // The octant holds a quarter of each axis plane's contact: of its area as
        // of its force.
        let area = [0, 1, 2].map(|i| 4.0 * summary.plane_area[i]);
        let mean_pressure = [0, 1, 2].map(|i| if area[i] > 0.0 { 4.0 * summary.plane_force[i] / area[i] } else { 0.0 });
        let side = delta.map(|d| 2.0 * r - d);
        let packing = self.packing;
        let cell_volume = packing.cell_factor() * (side[0] * side[1] * side[2]);
        let mut contact_force = [0.0; MAX_PLANES];
        let mut contact_area = [0.0; MAX_PLANES];
        let mut coordination = 0;
        for nb in packing.neighbours() {
            contact_force[nb.slot] = summary.plane_force[nb.slot] / nb.octant_share;
            contact_area[nb.slot] = summary.plane_area[nb.slot] / nb.octant_share;
            if summary.plane_force[nb.slot] > 0.0 {
                coordination += nb.contacts;
            }
        }
        let nominal_pressure = match packing {
            Packing::Sc => {
                [force[0] / (side[1] * side[2]), force[1] / (side[0] * side[2]), force[2] / (side[0] * side[1])]
            }
            _ => self.cell_stress(&contact_force, cell_volume),
        };
        let v0 = packing.cell_factor() * (8.0 * r * r * r);
        let vp = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
        let nq = self.geometry.n_quad();
        let points = &self.state.points;
        let particle_volume = 8.0
            * (0..self.mesh.n_cells())
                .map(|c| (0..nq).map(|q| self.geometry.dv(c, q) * points[c * nq + q].output.j).sum::<f64>())
                .sum::<f64>();
        let max_eqps = points.iter().map(|p| M::equivalent_plastic_strain(&p.committed)).fold(0.0, f64::max);
        StepRecord {
            step,
            displacement: disp,
            strain,
            force,
            area,
            mean_pressure,
            nominal_pressure,
            cell_volume,
            relative_density: vp / cell_volume,
            volumetric_constraint: (v0 - cell_volume) / (v0 - vp),
            particle_volume,
            max_penetration: summary.max_penetration,
            newton_iterations,
            max_eqps,
            branch,
            coordination,
            contact_force,
            contact_area,
            plastic_step_error,
        }
    }

    /// The mean stress of the cell (MPa, compression positive), diagonal of the
    /// Love–Weber average over the particle's contacts, `σ_ii = Σ_c F_c h_c n_ci² /
    /// V_cell`: contact `c` of normal force `F_c` on the plane of normal `n_c` at
    /// distance `h_c` (half the branch vector to the neighbour). For SC it is the
    /// punch force over the cell face, `F_x / (s_y s_z)`.
    /// `contact_force` is the force of one contact per plane slot.
    fn cell_stress(&self, contact_force: &PlaneValues, cell_volume: f64) -> [f64; 3] {
        let planes = self.planes(self.state.path_parameter);
        let mut sigma = [0.0; 3];
        for nb in self.packing.neighbours() {
            let k = nb.slot;
            for (i, s) in sigma.iter_mut().enumerate() {
                *s += nb.contacts as f64 * contact_force[k] * planes.distance[k] * planes.normal[k][i].powi(2);
            }
        }
        sigma.map(|s| s / cell_volume)
    }

    /// Reaction forces of the symmetry rollers per axis (octant, N): the sum of the
    /// internal forces over the constrained DOFs of each axis at the converged state.
    /// By equilibrium of the octant each equals the force of punch `i`.
    pub fn reactions(&mut self) -> [f64; 3] {
        let u = self.state.u.clone();
        let planes = self.planes(self.state.path_parameter);
        let saved = self.state.points.clone();
        let _ = self.assemble_cells(&u, &planes, false, true);
        // Remove the contact part: only internal forces are reactions of the rollers.
        let mut contact = vec![0.0; u.len()];
        self.contact.residual(&self.mesh.coords, &u, &self.contact_load(&planes), &mut contact);
        self.state.points = saved;
        let mut out = [0.0; 3];
        for (d, &fixed) in self.dofs.fixed.iter().enumerate() {
            if fixed {
                out[d % 3] += self.work.residual[d] - contact[d];
            }
        }
        out
    }

    /// Contact residual summed per axis over all nodes (octant, N).
    pub fn contact_nodal_sum(&self) -> [f64; 3] {
        let planes = self.planes(self.state.path_parameter);
        let mut contact = vec![0.0; self.state.u.len()];
        self.contact.residual(&self.mesh.coords, &self.state.u, &self.contact_load(&planes), &mut contact);
        let mut out = [0.0; 3];
        for (d, v) in contact.iter().enumerate() {
            out[d % 3] += v;
        }
        out
    }

    /// Cell averages of the volume fields at the current state.
    pub fn cell_fields(&self) -> Vec<CellFields> {
        let nq = self.geometry.n_quad();
        (0..self.mesh.n_cells())
            .map(|c| {
                let mut sum = CellFields::default();
                let mut volume = 0.0;
                for q in 0..nq {
                    let w = self.geometry.dv(c, q);
                    let p = &self.state.points[c * nq + q];
                    let sigma = p.output.cauchy;
                    sum.von_mises += w * von_mises(&sigma);
                    sum.pressure -= w * sigma.trace() / 3.0;
                    sum.eqps += w * M::equivalent_plastic_strain(&p.trial);
                    for i in 0..3 {
                        for j in 0..3 {
                            sum.cauchy[3 * i + j] += w * sigma[(i, j)];
                        }
                    }
                    volume += w;
                }
                sum.von_mises /= volume;
                sum.pressure /= volume;
                sum.eqps /= volume;
                sum.cauchy.iter_mut().for_each(|v| *v /= volume);
                let mean = nalgebra::Matrix3::from_row_slice(&sum.cauchy);
                sum.max_principal = mean.symmetric_eigenvalues().max();
                sum
            })
            .collect()
    }

    /// Contact pressure of each punch on each curved face (MPa), the mean over the
    /// face's contact points, in the order of [`crate::contact::ContactSurface::face`].
    pub fn face_pressures(&self) -> Vec<PlaneValues> {
        let planes = self.planes(self.state.path_parameter);
        let pr = self.contact.pressures(&self.mesh.coords, &self.state.u, &self.contact_load(&planes));
        let per_face = pr.len() / self.contact.n_faces().max(1);
        pr.chunks(per_face.max(1))
            .map(|c| {
                let mut m = [0.0; MAX_PLANES];
                for p in c {
                    for i in 0..MAX_PLANES {
                        m[i] += p[i] / c.len() as f64;
                    }
                }
                m
            })
            .collect()
    }

    /// Every contact point of punch z: (distance from the z axis, gap, pressure).
    pub fn contact_profile(&self) -> Vec<(f64, f64, f64)> {
        let planes = self.planes(self.state.path_parameter);
        let pr = self.contact.pressures(&self.mesh.coords, &self.state.u, &self.contact_load(&planes));
        let pts = self.contact.positions(&self.mesh.coords, &self.state.u);
        pts.iter()
            .zip(&pr)
            .map(|(x, p)| ((x[0] * x[0] + x[1] * x[1]).sqrt(), planes.distance[2] - x[2], p[2]))
            .collect()
    }

    /// Punch strain `ε_i` at which punch `i` first touches a contact point of the
    /// undeformed particle (its smallest initial gap over the dominant-strain
    /// fraction of that punch): the discrete model's contact starts there, not at
    /// zero, since the contact points lie off the poles. `None` for an absent or
    /// still punch, and in a packing other than SC (its axis planes are second
    /// neighbours, not punches).
    pub fn first_contact_strains(&self) -> [Option<f64>; 3] {
        let zero = vec![0.0; self.state.u.len()];
        let pts = self.contact.positions(&self.mesh.coords, &zero);
        let r = self.radius();
        [0, 1, 2].map(|i| {
            let present = self.planes_in_use[i] && self.packing == Packing::Sc;
            present.then(|| pts.iter().map(|x| (r - x[i]) / r).fold(f64::INFINITY, f64::min))
        })
    }
}

/// What the first unloading branch of a history shows, per axis (strains are
/// punch strains `u_i / R`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct UnloadingSummary {
    /// Strain and whole-particle force at the reversal (the last loading step).
    pub peak_strain: [f64; 3],
    pub peak_force: [f64; 3],
    /// Strain at which the punch let go: the first unloading step with zero force
    /// (within the lift-off tolerance of it); `None` for a punch that carried no
    /// force at the peak or had not let go when the history ends.
    pub liftoff_strain: [Option<f64>; 3],
    /// The residual strain: lift-off minus first contact on loading (the contact
    /// points lie off the poles, so the discrete contact starts at a small strain
    /// rather than at zero; an elastic particle lets go exactly there).
    pub residual_strain: [Option<f64>; 3],
    /// Elastic recovery `peak − lift-off`.
    pub elastic_recovery: [Option<f64>; 3],
}

/// The [`UnloadingSummary`] of `history` (`None` without an unloading step), with
/// `first_contact` the strains of first contact ([`Simulation::first_contact_strains`]).
pub fn unloading_summary(history: &[StepRecord], first_contact: [Option<f64>; 3]) -> Option<UnloadingSummary> {
    let turn = history.iter().position(|r| r.branch == Branch::Unloading)?;
    let peak = if turn > 0 { history[turn - 1] } else { StepRecord::default() };
    let branch = history[turn..].iter().take_while(|r| r.branch == Branch::Unloading);
    let mut liftoff = [None; 3];
    for r in branch {
        for i in 0..3 {
            if liftoff[i].is_none() && peak.force[i] > 0.0 && r.force[i] <= 0.0 {
                liftoff[i] = Some(r.strain[i]);
            }
        }
    }
    Some(UnloadingSummary {
        peak_strain: peak.strain,
        peak_force: peak.force,
        liftoff_strain: liftoff,
        residual_strain: [0, 1, 2].map(|i| Some(liftoff[i]? - first_contact[i]?)),
        elastic_recovery: [0, 1, 2].map(|i| Some(peak.strain[i] - liftoff[i]?)),
    })
}
