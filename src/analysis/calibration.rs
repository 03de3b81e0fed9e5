//! The data of a calibration: ensemble means per signal, evaluated
//! parameter vectors, published figures beside the model's values, fitted
//! parameters and the outcome a report is made from.
//!
//! Plain data, no behaviour beyond reading it: the search that fills it is
//! `session::calibrate`, the rendering `report::calibration`.

use super::fit::LocalFit;
use super::objective::{self, ResidualSet};
use super::psd::Psd;
use crate::model::MountKind;

/// One signal of a record or of an ensemble mean.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalSummary {
    pub name: String,
    /// PSD of the unweighted signal (ensemble mean for a model).
    pub psd: Psd,
    /// Power in each objective band.
    pub band_power: Vec<f64>,
    /// ISO 2631-1 weighted RMS (ensemble mean).
    pub weighted_rms: f64,
    /// Largest PSD value in the paper's band (ensemble mean of members').
    pub band_max_psd: f64,
}

/// One mount's ensemble mean at a parameter vector.
#[derive(Debug, Clone, PartialEq)]
pub struct CaseResult {
    pub mount: MountKind,
    pub signals: Vec<SignalSummary>,
}

/// One evaluated parameter vector.
#[derive(Debug, Clone)]
pub struct Evaluation {
    pub theta: Vec<f64>,
    /// The ensemble means, or why the model could not run there.
    pub cases: Result<Vec<CaseResult>, String>,
    pub sets: Vec<ResidualSet>,
    /// `+∞` where the model could not run.
    pub objective: f64,
}

impl Evaluation {
    /// The weighted residual vector (sum of squares = objective).
    pub fn residuals(&self) -> Vec<f64> {
        objective::weighted(&self.sets)
    }
}

/// A published figure beside the model's value of it (band maxima in the
/// signal's PSD unit, weighted-RMS changes in %).
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    pub name: String,
    pub target: f64,
    pub model: f64,
    pub set: ResidualSet,
}

/// One fitted parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct FittedParameter {
    pub path: String,
    pub mount: Option<MountKind>,
    pub initial: f64,
    pub fitted: f64,
    pub min: f64,
    pub max: f64,
    pub std_error: Option<f64>,
    /// `‖∂r/∂q‖` at the fit (per e-fold for a log parameter).
    pub sensitivity: f64,
    pub at_bound: bool,
}

/// What a calibration found.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub parameters: Vec<FittedParameter>,
    pub initial: Evaluation,
    pub best: Evaluation,
    /// Every optimiser evaluation in order (memoised repeats excluded).
    pub history: Vec<Evaluation>,
    pub jacobian_evaluations: usize,
    pub converged: bool,
    pub termination: String,
    pub local: LocalFit,
    pub target: TargetSummary,
    pub warnings: Vec<String>,
}

/// What the fit aimed at.
#[derive(Debug, Clone, PartialEq)]
pub enum TargetSummary {
    /// A measured record: its signals over the analysed window.
    Record { origin: String, signals: Vec<SignalSummary> },
    /// Published figures: the initial and the fitted model beside each.
    Figures { origin: String, initial: Vec<Figure>, best: Vec<Figure> },
}
