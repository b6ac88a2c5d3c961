//! Solver settings and the report of the last solve.
use super::SolverError;

/// Which algorithm minimises the energy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Quasi-static XPBD as vertex-block Gauss–Seidel over graph colours (module `xpbd`).
    Xpbd,
    /// Trust-region Newton on the exact Hessian, preconditioned by the last factorization
    /// (exact, else PSD-projected per element; module `newton`).
    Newton,
}

impl Method {
    /// The name used in the Python API.
    pub fn name(self) -> &'static str {
        match self {
            Method::Xpbd => "xpbd",
            Method::Newton => "newton",
        }
    }

    /// The iteration cap used when none is given: XPBD sweeps are cheap and converge linearly,
    /// Newton iterations are expensive and converge in a handful.
    pub fn default_max_iterations(self) -> usize {
        match self {
            Method::Xpbd => 20_000,
            Method::Newton => 50,
        }
    }

    /// Parses a method name.
    ///
    /// # Errors
    /// [`SolverError::InvalidParameter`] for an unknown name.
    pub fn from_name(name: &str) -> Result<Self, SolverError> {
        match name {
            "xpbd" => Ok(Method::Xpbd),
            "newton" => Ok(Method::Newton),
            other => Err(SolverError::InvalidParameter(format!(
                "unknown solver method {other:?} (available: \"xpbd\", \"newton\")"
            ))),
        }
    }
}

/// How far and how long to iterate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolverParams {
    /// The algorithm.
    pub method: Method,
    /// Iteration cap; at the cap the last iterate is returned with `converged = false`.
    pub max_iterations: usize,
    /// Stop when the dimensionless residual (max free-vertex |∇E| / characteristic edge force)
    /// is at or below this.
    pub tolerance: f64,
    /// Raise [`SolverError::NotConverged`] at the cap instead of returning the last iterate.
    pub strict: bool,
    /// Over-relaxation factor ω ∈ (0, 2) of the XPBD Gauss–Seidel sweeps (1 = plain). The
    /// default 1.85 took the fewest iterations on the 5 mm and 4 mm groove phantoms
    /// (`benchmarks/solver_convergence.py`); finer meshes favour values closer to 2.
    pub relaxation: f64,
}

impl Default for SolverParams {
    /// Newton is the default: on a 0.8 mm warm step of the default model it reaches residual
    /// 1e-8 several times faster than XPBD (`benchmarks/jacobian.py`).
    fn default() -> Self {
        Self {
            method: Method::Newton,
            max_iterations: Method::Newton.default_max_iterations(),
            tolerance: 1e-10,
            strict: false,
            relaxation: 1.85,
        }
    }
}

impl SolverParams {
    /// The defaults for `method`, with that method's iteration cap.
    pub fn for_method(method: Method) -> Self {
        Self {
            method,
            max_iterations: method.default_max_iterations(),
            ..Self::default()
        }
    }

    /// Checks the ranges.
    ///
    /// # Errors
    /// [`SolverError::InvalidParameter`] for a zero cap or a tolerance that is not > 0.
    pub fn validate(&self) -> Result<(), SolverError> {
        if self.max_iterations == 0 {
            return Err(SolverError::InvalidParameter(
                "max_iterations must be at least 1".into(),
            ));
        }
        if !(self.tolerance.is_finite() && self.tolerance > 0.0) {
            return Err(SolverError::InvalidParameter(format!(
                "tolerance must be finite and > 0, got {}",
                self.tolerance
            )));
        }
        if !(self.relaxation > 0.0 && self.relaxation < 2.0) {
            return Err(SolverError::InvalidParameter(format!(
                "relaxation must be in (0, 2), got {}",
                self.relaxation
            )));
        }
        Ok(())
    }
}

/// What the last solve did.
#[derive(Debug, Clone, PartialEq)]
pub struct SolveReport {
    /// The algorithm used.
    pub method: Method,
    /// Iterations run (sweeps over all colours).
    pub iterations: usize,
    /// Whether the residual reached the tolerance.
    pub converged: bool,
    /// Final dimensionless residual.
    pub residual: f64,
    /// Residual before the first iteration, then after each one (`iterations + 1` values).
    pub residual_history: Vec<f64>,
    /// Wall time (s) since the solve started, at each entry of `residual_history`.
    pub time_history: Vec<f64>,
    /// CG iterations of the linear solves (Newton; 0 for XPBD).
    pub linear_iterations: usize,
    /// Fresh numeric factorizations (Newton; 0 for XPBD).
    pub factorizations: usize,
    /// Of the iterations, Newton's local steps on the few vertices that still hold the
    /// residual (0 for XPBD).
    pub local_steps: usize,
}

impl SolveReport {
    /// An empty report for `method`.
    pub fn new(method: Method) -> Self {
        Self {
            method,
            iterations: 0,
            converged: false,
            residual: f64::INFINITY,
            residual_history: Vec::new(),
            time_history: Vec::new(),
            linear_iterations: 0,
            factorizations: 0,
            local_steps: 0,
        }
    }

    /// Appends a residual and its time stamp (s).
    pub fn record(&mut self, residual: f64, seconds: f64) {
        self.residual = residual;
        self.residual_history.push(residual);
        self.time_history.push(seconds);
    }
}
