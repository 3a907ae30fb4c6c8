//! The default control strategy of BSM1 (Alex et al. 2008, the BSM1 description; parameters as
//! in the IWA MATLAB code, restated by bsm2-python 0.0.16 `aerationcontrolinit_bsm1.py`): two PI
//! loops with anti-windup,
//!
//! - DO in reactor 5 by KLa5: set point S_O5 = 2 g/m3, K = 25 (1/d)/(g/m3), Ti = 0.002 d,
//!   Tt = 0.001 d, KLa5 in [0, 360] 1/d (or the study's box [0, 240], [`PiParams::study_box`]);
//! - nitrate in reactor 2 by Qa: set point S_NO2 = 1 g N/m3, K = 10 000 m3/d/(g N/m3),
//!   Ti = 0.025 d, Tt = 0.015 d, Qa in [0, 92 230] m3/d,
//!
//! each `u_c = u_0 + K e + I`, `u = min(max(u_c, lo), hi)`, `dI/dt = K/Ti e + (u - u_c)/Tt`
//! with `e = set point - measurement` (the offsets u_0 = 144 1/d and 18 500 m3/d only shift I).
//!
//! **Integration with the plant.** The controller is continuous and its states are appended to the
//! 145 plant states, so one stiff TR-BDF2 run with the exact CasADi Jacobian integrates plant and
//! controller together ([`Bsm1Pi`] is a [`Plant`]); there is no control interval to choose and no
//! sample-and-hold error. The saturation is a kink that the step control resolves. The inputs
//! of [`Bsm1Pi`] are the two set points (S_O5, S_NO2); its outputs are the 41 BSM1 outputs
//! followed by the applied KLa5 and Qa. The choice does not move the indices: on the dry-weather
//! protocol (days 7-14) the continuous loop gives EQ 6087.5, OCI 16365.0; the sampled route
//! [`run_sampled`] gives EQ 6088.4 / OCI 16365.0 with a 1-min control interval and 6087.7 /
//! 16364.9 with 15 s; tightening the integrator to rtol = atol = 1e-8 leaves EQ and OCI unchanged
//! to 0.1 (measured 2026-12-17 with `cargo run --release --example bsm1_pi -- dry`, adding
//! `--sampled-minutes 1`, `--sampled-minutes 0.25` or `--rtol 1e-8 --atol 1e-8`).
//!
//! **Sensors and actuators.** Ideal by default. [`SensorModel::Benchmark`] adds the benchmark's
//! dynamics as chains of equal first-order lags, 1/(T s + 1)^n, as in the IWA MATLAB
//! `sensorinit.m`: DO sensor (class A) n = 2, T90 = 1 min (T = T90/3.89); nitrate sensor
//! (class B0) n = 8, T90 = 10 min (T = T90/11.7724); KLa5 actuator n = 2, T90 = 4 min
//! (T = T90/3.89); Qa is applied directly. The measuring ranges ([0, 10] and [0, 20]) are not
//! modelled. Sensor noise is not part of the ODE: the benchmark's default run adds it to the
//! measurements (std 0.025 of the range), which [`PiSimulation::advance`] allows through the set
//! points (e = (r - n) - y is the same as e = r - (y + n)).
//!
//! **Against the published figures** of the default strategy on dry weather (days 7-14, 2008
//! criteria: EQ 6123 kg PU/d, OCI 16382, N_tot > 18 for 18.3 % and S_NH > 4 for 17.1 % of the
//! time), measured 2026-12-17 with `cargo run --release --example bsm1_pi -- dry [options]`:
//!
//! | setting | EQ | OCI | N_tot > 18 | S_NH > 4 |
//! |---|---|---|---|---|
//! | ideal sensors (default) | 6087.5 (-0.58 %) | 16365.0 (-0.10 %) | 17.26 % | 16.82 % |
//! | `--sensors` (lags) | 6094.8 (-0.46 %) | 16364.9 (-0.10 %) | 17.56 % | 16.82 % |
//! | `--sensors --noise 1` | 6083.8 (-0.64 %) | 16364.7 (-0.10 %) | 17.26 % | 16.82 % |
//! | `--hold` (influent zero-order hold) | 6087.1 | 16375.0 | 17.26 % | 16.96 % |
//! | `--kla-max 240` | 6087.5 | 16365.0 | 17.26 % | 16.82 % |
//!
//! EQ and OCI are within 1 %. Settings that differ from the benchmark's MATLAB run: the
//! first-order hydraulic delay on reactor 1's inlet is not modelled (bsm1.md §12.11), the noise
//! is a seeded random stream rather than the official noise file, and the assessment integrates
//! by the trapezoid rule where the MATLAB script sums left samples. KLa5 peaks at 237.7 1/d on
//! dry weather without noise, so the [0, 240] box changes nothing there (with noise it peaks at
//! 253.5).
use super::{Bsm1, CONSTANT_INFLUENT, KLA5_DEFAULT, NX, NY, QA_DEFAULT, QA_MAX};
use crate::plant::{OperatingPoint, Plant, PlantInfo};
use crate::scalar::Scalar;

/// One PI loop with anti-windup (module docs).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PiLoop {
    pub setpoint: f64,
    pub k: f64,
    /// Integral time (d).
    pub ti: f64,
    /// Anti-windup tracking time (d).
    pub tt: f64,
    pub lo: f64,
    pub hi: f64,
    /// Output offset u_0 (shifts the integrator state only).
    pub offset: f64,
}

/// Sensor and actuator dynamics of the PI loops.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum SensorModel {
    Ideal,
    /// The benchmark's sensor and actuator lags (module docs), without noise.
    Benchmark,
}

/// Parameters of the default BSM1 control strategy.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PiParams {
    /// DO of reactor 5 by KLa5.
    pub oxygen: PiLoop,
    /// Nitrate of reactor 2 by Qa.
    pub nitrate: PiLoop,
    pub sensors: SensorModel,
}

/// DO sensor: 2 lags, T90 = 1 min.
pub const DO_SENSOR_T: f64 = 1.0 / 1440.0 / 3.89;
/// Nitrate sensor: 8 lags, T90 = 10 min.
pub const NO_SENSOR_T: f64 = 10.0 / 1440.0 / 11.7724;
/// KLa actuator: 2 lags, T90 = 4 min.
pub const KLA_ACTUATOR_T: f64 = 4.0 / 1440.0 / 3.89;
const DO_SENSOR_N: usize = 2;
const NO_SENSOR_N: usize = 8;
const KLA_ACTUATOR_N: usize = 2;
/// Number of sensor and actuator states of [`SensorModel::Benchmark`].
pub const SENSOR_STATES: usize = DO_SENSOR_N + NO_SENSOR_N + KLA_ACTUATOR_N;

impl PiParams {
    /// The benchmark's settings: KLa5 in [0, 360], ideal sensors.
    pub fn benchmark() -> Self {
        PiParams {
            oxygen: PiLoop {
                setpoint: 2.0,
                k: 25.0,
                ti: 0.002,
                tt: 0.001,
                lo: 0.0,
                hi: 360.0,
                offset: 144.0,
            },
            nitrate: PiLoop {
                setpoint: 1.0,
                k: 10000.0,
                ti: 0.025,
                tt: 0.015,
                lo: 0.0,
                hi: QA_MAX,
                offset: 18500.0,
            },
            sensors: SensorModel::Ideal,
        }
    }

    /// The benchmark's loops with KLa5 limited to the study's input box [0, 240].
    pub fn study_box() -> Self {
        let mut p = Self::benchmark();
        p.oxygen.hi = super::KLA5_MAX;
        p
    }

    pub fn with_sensors(mut self, sensors: SensorModel) -> Self {
        self.sensors = sensors;
        self
    }

    /// Error unless gains, times and limits are finite and positive where they must be.
    pub fn check(&self) -> Result<(), crate::ModelError> {
        for (name, l) in [("oxygen", &self.oxygen), ("nitrate", &self.nitrate)] {
            let vals = [l.setpoint, l.k, l.ti, l.tt, l.lo, l.hi, l.offset];
            if vals.iter().any(|v| !v.is_finite()) || l.ti <= 0.0 || l.tt <= 0.0 || l.lo > l.hi {
                return Err(crate::ModelError::Input(format!(
                    "PI {name} loop: need finite values, Ti > 0, Tt > 0 and lo <= hi (got {l:?})"
                )));
            }
        }
        Ok(())
    }
}

/// The BSM1 plant in closed loop with the default PI strategy (module docs).
#[derive(Debug, Clone)]
pub struct Bsm1Pi {
    pub plant: Bsm1,
    pub params: PiParams,
}

/// Index of the DO loop's integrator state.
pub const I_OXYGEN: usize = NX;
/// Index of the nitrate loop's integrator state.
pub const I_NITRATE: usize = NX + 1;
const SENSOR0: usize = NX + 2;
/// Outputs: the 41 BSM1 outputs, then the applied KLa5 (41) and Qa (42).
pub const NY_PI: usize = NY + 2;

fn clamp<S: Scalar>(v: &S, lo: f64, hi: f64) -> S {
    v.max(&S::c(lo)).min(&S::c(hi))
}

/// A chain of n equal first-order lags: derivatives of `z` driven by `input`.
fn lag_chain<S: Scalar>(input: &S, z: &[S], t: f64, out: &mut Vec<S>) {
    for i in 0..z.len() {
        let upstream = if i == 0 {
            input.clone()
        } else {
            z[i - 1].clone()
        };
        out.push((upstream - z[i].clone()) * (1.0 / t));
    }
}

impl Bsm1Pi {
    pub fn new(params: PiParams) -> Self {
        Bsm1Pi {
            plant: Bsm1::exact(),
            params,
        }
    }

    fn has_sensors(&self) -> bool {
        self.params.sensors == SensorModel::Benchmark
    }

    /// (measured S_O5, measured S_NO2, applied KLa5, applied Qa, controller KLa5 and Qa before
    /// and after saturation) from the extended state.
    fn signals<S: Scalar>(&self, x: &[S], sp: &[S]) -> Signals<S> {
        let so5 = x[Bsm1::reactor_index(5, super::asm1::SO)].clone();
        let sno2 = x[Bsm1::reactor_index(2, super::asm1::SNO)].clone();
        let (m_o, m_n) = if self.has_sensors() {
            (
                x[SENSOR0 + DO_SENSOR_N - 1].clone(),
                x[SENSOR0 + DO_SENSOR_N + NO_SENSOR_N - 1].clone(),
            )
        } else {
            (so5, sno2)
        };
        let (o, n) = (&self.params.oxygen, &self.params.nitrate);
        let e_o = sp[0].clone() - m_o;
        let e_n = sp[1].clone() - m_n;
        let kla_c = e_o.clone() * o.k + x[I_OXYGEN].clone() + o.offset;
        let qa_c = e_n.clone() * n.k + x[I_NITRATE].clone() + n.offset;
        let kla_s = clamp(&kla_c, o.lo, o.hi);
        let qa_s = clamp(&qa_c, n.lo, n.hi);
        let kla = if self.has_sensors() {
            x[SENSOR0 + DO_SENSOR_N + NO_SENSOR_N + KLA_ACTUATOR_N - 1].clone()
        } else {
            kla_s.clone()
        };
        let qa = qa_s.clone();
        Signals {
            e_o,
            e_n,
            kla_c,
            qa_c,
            kla_s,
            qa_s,
            kla,
            qa,
        }
    }

    /// The extended state for plant state `x` with the loops in equilibrium at the applied
    /// inputs `u = (KLa5, Qa)`: integrators chosen so that the controller outputs u, sensors at
    /// the true values, actuators at u.
    pub fn extend_state(&self, x: &[f64], u: [f64; 2]) -> Vec<f64> {
        let mut z = x[..NX].to_vec();
        let so5 = x[Bsm1::reactor_index(5, super::asm1::SO)];
        let sno2 = x[Bsm1::reactor_index(2, super::asm1::SNO)];
        let (o, n) = (&self.params.oxygen, &self.params.nitrate);
        z.push(u[0] - o.offset - o.k * (o.setpoint - so5));
        z.push(u[1] - n.offset - n.k * (n.setpoint - sno2));
        if self.has_sensors() {
            z.extend(std::iter::repeat_n(so5, DO_SENSOR_N));
            z.extend(std::iter::repeat_n(sno2, NO_SENSOR_N));
            z.extend(std::iter::repeat_n(u[0], KLA_ACTUATOR_N));
        }
        z
    }

    /// The set points (the inputs of this closed loop).
    pub fn setpoints(&self) -> Vec<f64> {
        vec![self.params.oxygen.setpoint, self.params.nitrate.setpoint]
    }
}

struct Signals<S> {
    e_o: S,
    e_n: S,
    kla_c: S,
    qa_c: S,
    kla_s: S,
    qa_s: S,
    kla: S,
    qa: S,
}

impl PlantInfo for Bsm1Pi {
    fn name(&self) -> &str {
        "bsm1-pi"
    }
    fn nx(&self) -> usize {
        NX + 2 + if self.has_sensors() { SENSOR_STATES } else { 0 }
    }
    fn nu(&self) -> usize {
        2
    }
    fn ny(&self) -> usize {
        NY_PI
    }
    fn nd(&self) -> usize {
        14
    }
    fn time_unit(&self) -> &'static str {
        "d"
    }
    fn state_names(&self) -> Vec<String> {
        let mut v = self.plant.state_names();
        v.push("I_KLa5".into());
        v.push("I_Qa".into());
        if self.has_sensors() {
            v.extend((1..=DO_SENSOR_N).map(|i| format!("SO5_sensor{i}")));
            v.extend((1..=NO_SENSOR_N).map(|i| format!("SNO2_sensor{i}")));
            v.extend((1..=KLA_ACTUATOR_N).map(|i| format!("KLa5_actuator{i}")));
        }
        v
    }
    fn input_names(&self) -> Vec<String> {
        vec!["SO5_ref".into(), "SNO2_ref".into()]
    }
    fn output_names(&self) -> Vec<String> {
        let mut v = super::output_names();
        v.push("KLa5".into());
        v.push("Qa".into());
        v
    }
    /// The reference open-loop steady state with the loops in equilibrium at the default inputs
    /// (KLa5 = 84, Qa = 55 338), set points, constant influent.
    fn nominal(&self) -> OperatingPoint {
        OperatingPoint {
            x: self.extend_state(&super::REFERENCE_STEADY_STATE, [KLA5_DEFAULT, QA_DEFAULT]),
            u: self.setpoints(),
            d: CONSTANT_INFLUENT.to_vec(),
        }
    }
    fn input_bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (vec![0.0, 0.0], vec![super::SO_SAT, 10.0])
    }
}

impl Plant for Bsm1Pi {
    fn rhs<S: Scalar>(&self, x: &[S], u: &[S], d: &[S]) -> Vec<S> {
        let s = self.signals(x, u);
        let (o, n) = (&self.params.oxygen, &self.params.nitrate);
        let mut dx = self.plant.rhs(&x[..NX], &[s.kla.clone(), s.qa.clone()], d);
        dx.push(s.e_o * (o.k / o.ti) + (s.kla_s.clone() - s.kla_c) * (1.0 / o.tt));
        dx.push(s.e_n * (n.k / n.ti) + (s.qa_s.clone() - s.qa_c) * (1.0 / n.tt));
        if self.has_sensors() {
            let so5 = x[Bsm1::reactor_index(5, super::asm1::SO)].clone();
            let sno2 = x[Bsm1::reactor_index(2, super::asm1::SNO)].clone();
            let mut k = SENSOR0;
            lag_chain(&so5, &x[k..k + DO_SENSOR_N], DO_SENSOR_T, &mut dx);
            k += DO_SENSOR_N;
            lag_chain(&sno2, &x[k..k + NO_SENSOR_N], NO_SENSOR_T, &mut dx);
            k += NO_SENSOR_N;
            lag_chain(&s.kla_s, &x[k..k + KLA_ACTUATOR_N], KLA_ACTUATOR_T, &mut dx);
        }
        dx
    }

    fn output<S: Scalar>(&self, x: &[S], u: &[S], d: &[S]) -> Vec<S> {
        let s = self.signals(x, u);
        let mut y = self
            .plant
            .output(&x[..NX], &[s.kla.clone(), s.qa.clone()], d);
        y.push(s.kla);
        y.push(s.qa);
        y
    }

    /// The BSM1 stage cost at the applied inputs (outputs 41 and 42).
    fn stage_cost<S: Scalar>(&self, y: &[S], _u: &[S]) -> S {
        self.plant.stage_cost(&y[..NY], &y[NY..NY_PI])
    }
}

/// A sampled closed-loop trajectory of [`Bsm1Pi`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PiTrajectory {
    /// Sample times (d).
    pub t: Vec<f64>,
    /// Outputs at the samples ([`NY_PI`] values: 41 BSM1 outputs, KLa5, Qa).
    pub y: Vec<Vec<f64>>,
    /// Influent flow Q0 at the samples (m3/d).
    pub q0: Vec<f64>,
    /// Extended state at the end.
    pub x_end: Vec<f64>,
}

impl PiTrajectory {
    /// Samples for [`super::indices::Performance`] and [`super::assessment::Assessment`]:
    /// u = (KLa5, Qa) applied, Qe = Q0 - Qw.
    pub fn samples(&self) -> Vec<super::indices::Sample<'_>> {
        (0..self.t.len())
            .map(|k| super::indices::Sample {
                t: self.t[k],
                y: &self.y[k][..NY],
                u: &self.y[k][NY..NY_PI],
                qe: self.q0[k] - super::QW,
            })
            .collect()
    }
}

/// Simulates [`Bsm1Pi`] with the project's stiff simulator (one CasADi Jacobian for the run).
pub struct PiSimulation<'a> {
    pi: &'a Bsm1Pi,
    sim: crate::simulate::Simulator<'a>,
    /// Hold each influent sample over its sampling interval instead of interpolating linearly
    /// (the IWA MATLAB files are prepared for a zero-order hold; see [`Self::run`]).
    pub hold_influent: bool,
}

impl<'a> PiSimulation<'a> {
    pub fn new(
        pi: &'a Bsm1Pi,
        options: crate::integrator::OdeOptions,
    ) -> Result<Self, crate::ModelError> {
        pi.params.check()?;
        Ok(PiSimulation {
            pi,
            sim: crate::simulate::Simulator::new(pi, options)?,
            hold_influent: false,
        })
    }

    /// Integrator counters so far.
    pub fn stats(&self) -> crate::integrator::OdeStats {
        self.sim.stats()
    }

    /// Advance the extended state `x` from `a` to `b` with set points `setpoints` held (for
    /// loops that change them, e.g. to inject sensor noise).
    pub fn advance(
        &mut self,
        x: &mut [f64],
        setpoints: &[f64],
        a: f64,
        b: f64,
        influent: &super::influent::Influent,
    ) -> Result<(), crate::ModelError> {
        self.sim.advance(x, setpoints, a, b, influent)
    }

    /// Run from `x0` (extended state) over [t0, t1] with `influent`, sampling every `dt` d (and at
    /// t1). The influent must cover the run ([`super::influent::Influent::check_covers`]). With
    /// `hold_influent`, each interval [t_k, t_k + dt] sees the influent at t_k, constant (exact
    /// zero-order hold when dt is the file's sampling interval and the samples align).
    pub fn run(
        &mut self,
        x0: &[f64],
        influent: &super::influent::Influent,
        t0: f64,
        t1: f64,
        dt: f64,
    ) -> Result<PiTrajectory, crate::ModelError> {
        if !(t1 > t0 && dt > 0.0 && t0.is_finite() && t1.is_finite()) {
            return Err(crate::ModelError::Input(format!(
                "PI run: need t0 < t1 and dt > 0 (got {t0}, {t1}, {dt})"
            )));
        }
        influent.check_covers(t0, t1)?;
        let u = self.pi.setpoints();
        let mut x = x0.to_vec();
        let n = ((t1 - t0) / dt - 1e-9).ceil() as usize;
        let mut traj = PiTrajectory {
            t: Vec::with_capacity(n + 1),
            y: Vec::with_capacity(n + 1),
            q0: Vec::with_capacity(n + 1),
            x_end: vec![],
        };
        let record = |t: f64, x: &[f64], traj: &mut PiTrajectory| {
            let d = influent.at(t);
            let y = self.pi.output(x, &u, &d);
            traj.t.push(t);
            traj.y.push(y);
            traj.q0.push(d[13]);
        };
        record(t0, &x, &mut traj);
        for k in 0..n {
            let a = t0 + k as f64 * dt;
            let b = (t0 + (k + 1) as f64 * dt).min(t1);
            if self.hold_influent {
                let held = crate::simulate::ConstantDisturbance(influent.at(a).to_vec());
                self.sim.advance(&mut x, &u, a, b, &held)?;
            } else {
                self.sim.advance(&mut x, &u, a, b, influent)?;
            }
            record(b, &x, &mut traj);
        }
        traj.x_end = x;
        Ok(traj)
    }
}

/// The BSM1 benchmark protocol for a closed loop: `stabilise` days on constant influent from the
/// loop's nominal state (100 d in the benchmark), then the scenario over [0, `days`] sampled
/// every 15 min, assessed over [`eval_from`, `days`] (days 7-14 for the 14-day files).
pub fn benchmark_protocol(
    pi: &Bsm1Pi,
    influent: &super::influent::Influent,
    stabilise: f64,
    days: f64,
    eval_from: f64,
    options: crate::integrator::OdeOptions,
) -> Result<(PiTrajectory, super::assessment::Assessment), crate::ModelError> {
    let mut sim = PiSimulation::new(pi, options)?;
    let x0 = pi.nominal().x;
    let constant = super::influent::Influent::Constant(CONSTANT_INFLUENT);
    let stable = if stabilise > 0.0 {
        sim.run(&x0, &constant, -stabilise, 0.0, 1.0)?.x_end
    } else {
        x0
    };
    let traj = sim.run(
        &stable,
        influent,
        0.0,
        days,
        super::influent_files::SAMPLE_INTERVAL,
    )?;
    let assessment = super::assessment::Assessment::evaluate(&traj.samples(), eval_from, days)?;
    Ok((traj, assessment))
}

/// A second route to the same control law, for cross-checks: the PI loops as a sampled
/// controller with period `h` (d) on the plain [`Bsm1`] plant, ideal sensors, inputs held between
/// samples and the integrators advanced by forward Euler,
/// `I_k+1 = I_k + h (K/Ti e_k + (u_k - u_c,k)/Tt)`. It converges to [`Bsm1Pi`] as h -> 0.
/// `x0` is an extended state of [`Bsm1Pi`] with ideal sensors (145 plant states + 2
/// integrators); `sample_dt` must be a multiple of `h`.
pub fn run_sampled(
    params: &PiParams,
    x0: &[f64],
    influent: &super::influent::Influent,
    t0: f64,
    t1: f64,
    h: f64,
    sample_dt: f64,
    options: crate::integrator::OdeOptions,
) -> Result<PiTrajectory, crate::ModelError> {
    params.check()?;
    let per = (sample_dt / h).round();
    if params.sensors != SensorModel::Ideal
        || x0.len() != NX + 2
        || !(h > 0.0 && per >= 1.0 && (per * h - sample_dt).abs() < 1e-9 * sample_dt)
    {
        return Err(crate::ModelError::Input(
            "sampled PI: ideal sensors, a state of 147 values and sample_dt a multiple of h".into(),
        ));
    }
    influent.check_covers(t0, t1)?;
    let plant = Bsm1::exact();
    let mut sim = crate::simulate::Simulator::new(&plant, options)?;
    let (o, n) = (&params.oxygen, &params.nitrate);
    let mut x = x0[..NX].to_vec();
    let mut integ = [x0[I_OXYGEN], x0[I_NITRATE]];
    let steps = ((t1 - t0) / h - 1e-9).ceil() as usize;
    let per = per as usize;
    let mut traj = PiTrajectory {
        t: vec![],
        y: vec![],
        q0: vec![],
        x_end: vec![],
    };
    let law = |x: &[f64], integ: &[f64; 2]| {
        let e_o = o.setpoint - x[Bsm1::reactor_index(5, super::asm1::SO)];
        let e_n = n.setpoint - x[Bsm1::reactor_index(2, super::asm1::SNO)];
        let kla_c = o.offset + o.k * e_o + integ[0];
        let qa_c = n.offset + n.k * e_n + integ[1];
        let u = [kla_c.clamp(o.lo, o.hi), qa_c.clamp(n.lo, n.hi)];
        let di = [
            o.k / o.ti * e_o + (u[0] - kla_c) / o.tt,
            n.k / n.ti * e_n + (u[1] - qa_c) / n.tt,
        ];
        (u, di)
    };
    for k in 0..=steps {
        let t = (t0 + k as f64 * h).min(t1);
        let (u, di) = law(&x, &integ);
        if k % per == 0 || k == steps {
            let d = influent.at(t);
            let mut y = plant.output(&x, &u, &d);
            y.extend_from_slice(&u);
            traj.t.push(t);
            traj.y.push(y);
            traj.q0.push(d[13]);
        }
        if k == steps {
            break;
        }
        let b = (t0 + (k + 1) as f64 * h).min(t1);
        sim.advance(&mut x, &u, t, b, influent)?;
        integ[0] += (b - t) * di[0];
        integ[1] += (b - t) * di[1];
    }
    x.extend_from_slice(&integ);
    traj.x_end = x;
    Ok(traj)
}
