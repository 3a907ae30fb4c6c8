//! The solvers of a horizon: the objective's stage costs, the output disturbance, the flat NLP
//! for IPOPT, the QP and RTI methods, and its stage-wise form for fatrop.
use super::*;

/// The tracking objective's least-squares residuals on the horizon's inputs and outputs, in
/// the order of [`stage_costs`]: the stage costs are their sum of squares (sqrt(q_k) (y_ji -
/// y_s,k) / y_norm,k and sqrt(r_m) (u_jm - u_s,m) / u_norm,m); `None` for the economic
/// objective. The Gauss-Newton Hessian of [`super::super::rti`] is built on them.
fn tracking_residuals<E: Expr>(u: &[E], y: &[E], objective: &Objective) -> Result<Option<E>> {
    let Objective::Tracking {
        outputs,
        q,
        r,
        pf,
        y_s,
        u_s,
        y_norm,
        u_norm,
    } = objective
    else {
        return Ok(None);
    };
    let n = u.len();
    let mut res = Vec::new();
    for j in 0..=n {
        let yj = y[j].elements()?;
        for (k, &i) in outputs.iter().enumerate() {
            let wgt = if j < n { q[k] } else { pf[k] };
            res.push((yj[i].clone() - y_s[k]) * (wgt.sqrt() / y_norm[k]));
        }
        if j < n {
            for (m, um) in u[j].elements()?.into_iter().enumerate() {
                res.push((um - u_s[m]) * (r[m].sqrt() / u_norm[m]));
            }
        }
    }
    Ok(Some(E::vertcat(&res)?))
}

/// The objective's stage costs on the horizon's inputs u_0..u_{N-1} and outputs y_0..y_N
/// (without the slacks' penalties); tracking with `u_target` (symbols) instead of the fixed u_s.
fn stage_costs<E: Expr>(
    u: &[E],
    y: &[E],
    u_target: Option<&[E]>,
    objective: &Objective,
    cost_plant: &dyn DynPlant,
) -> Result<E> {
    let n = u.len();
    let ny = y[0].rows();
    let mut cost = E::constant(0.0);
    match objective {
        Objective::Tracking {
            outputs,
            q,
            r,
            pf,
            y_s,
            u_s,
            y_norm,
            u_norm,
        } => {
            if outputs.len() != q.len() || outputs.len() != pf.len() || outputs.len() != y_s.len() {
                bail!("tracking weights do not match the tracked outputs");
            }
            for j in 0..=n {
                let yj = y[j].elements()?;
                for (k, &i) in outputs.iter().enumerate() {
                    if i >= ny {
                        bail!("tracked output {i} does not exist (the model has {ny} outputs)");
                    }
                    let wgt = if j < n { q[k] } else { pf[k] };
                    cost = cost + ((yj[i].clone() - y_s[k]) / y_norm[k]).sq() * wgt;
                }
                if j < n {
                    let uj = u[j].elements()?;
                    for m in 0..uj.len() {
                        let dev = match u_target {
                            Some(us) => uj[m].clone() - us[m].clone(),
                            None => uj[m].clone() - u_s[m],
                        };
                        cost = cost + (dev / u_norm[m]).sq() * r[m];
                    }
                }
            }
        }
        Objective::Economic => {
            // l_e as one SX Function, called on every step (inlined in SX, a call node in MX).
            let (ys, us) = (Sx::sym("y", ny, 1)?, Sx::sym("u", u[0].rows(), 1)?);
            let l = Function::new(
                "stage_cost",
                &[("y", &ys), ("u", &us)],
                &[("l", &cost_plant.stage_cost_sx(&ys, &us)?)],
            )?;
            for j in 0..n {
                cost = cost + l.call(&[&y[j], &u[j]])?.remove(0);
            }
        }
    }
    Ok(cost)
}

/// With an output disturbance ([`ControllerOptions::disturbance`]): the horizon with
/// y_j + d from `first_output` on (y_j + d_j with a per-step disturbance) and p = [p; d]
/// (economic) or [p; d; u_s] (tracking, u_s the input target, returned as its elements);
/// without one, the horizon as it is.
fn with_disturbance<E: Expr>(
    h: &Symbolic<E>,
    objective: &Objective,
    opts: &ControllerOptions,
) -> Result<(Symbolic<E>, Option<Vec<E>>)> {
    let ny = h.y[0].rows();
    let nu = h.u[0].rows();
    // With an output disturbance: y_j + d from `first_output` on, and the tracking input target
    // as parameters after d.
    let (y_pred, p_all, u_target) = match opts.disturbance {
        None => (h.y.clone(), h.p.clone(), None),
        Some(od) => {
            // One block of ny values per predicted step with a per-step disturbance (the NN).
            let d = E::sym("d", od.len(ny), 1)?;
            let y: Vec<E> =
                h.y.iter()
                    .enumerate()
                    .map(|(j, y)| match od.block(j) {
                        Some(b) => Ok(y.clone() + d.rows_range(b * ny..(b + 1) * ny)?),
                        None => Ok(y.clone()),
                    })
                    .collect::<Result<_>>()?;
            match objective {
                Objective::Tracking { .. } => {
                    let us = E::sym("u_s", nu, 1)?;
                    let p = E::vertcat(&[h.p.clone(), d, us.clone()])?;
                    (y, p, Some(us.elements()?))
                }
                Objective::Economic => (y, E::vertcat(&[h.p.clone(), d])?, None),
            }
        }
    };
    let h = Symbolic {
        w: h.w.clone(),
        p: p_all,
        u: h.u.clone(),
        y: y_pred,
        g: h.g.clone(),
    };
    Ok((h, u_target))
}

/// The tracked outputs lifted ([`TrackedForm::Lifted`]): the outputs y_j with each tracked
/// entry replaced by its variable z_jk (the objective's view), z (step by step, tracked output
/// by output) and the rows z_jk - y_jk.
fn lifted_tracked<E: Expr>(y: &[E], outputs: &[usize]) -> Result<(Vec<E>, E, E)> {
    let nt = outputs.len();
    let z = E::sym("z", nt * y.len(), 1)?;
    let zs = z.elements()?;
    let mut y_cost = Vec::with_capacity(y.len());
    let mut rows = Vec::with_capacity(zs.len());
    for (j, yj) in y.iter().enumerate() {
        let mut el = yj.elements()?;
        for (k, &i) in outputs.iter().enumerate() {
            if i >= el.len() {
                bail!(
                    "tracked output {i} does not exist (the model has {} outputs)",
                    el.len()
                );
            }
            let zk = zs[j * nt + k].clone();
            rows.push(zk.clone() - el[i].clone());
            el[i] = zk;
        }
        y_cost.push(E::vertcat(&el)?);
    }
    Ok((y_cost, z, E::vertcat(&rows)?))
}

/// The cold and warm solvers of a horizon: objective, slacks s >= 0 with y + s >= 0, with
/// `limits` (the one-stage limit function, the limits b, the penalty weight) the limit slacks
/// t >= 0 with q(y_j) - t_j <= b, and with `lift_tracked` the tracked outputs' variables z after
/// them ([`lifted_tracked`]; IPOPT only).
pub(super) fn solvers<E: Expr>(
    h: &Symbolic<E>,
    layout: Option<&Layout>,
    objective: &Objective,
    cost_plant: &dyn DynPlant,
    opts: &ControllerOptions,
    limits: Option<&(Function, Vec<f64>, f64)>,
    lift_tracked: bool,
) -> Result<(Solver, Solver, Function)> {
    let (h, u_target) = with_disturbance(h, objective, opts)?;
    let h = &h;
    if opts.disturbance.is_some() && !opts.solver.takes_output_disturbance() {
        bail!(
            "--estimator output-disturbance works with --solver ipopt or qp, not {}",
            opts.solver.name()
        );
    }
    let n = h.u.len();
    let ny = h.y[0].rows();
    let s = E::sym("s", ny * (n + 1), 1)?;
    let lifted = match objective {
        Objective::Tracking { outputs, .. } if lift_tracked => {
            if opts.solver != Method::Ipopt {
                bail!("lifted tracked outputs apply to --solver ipopt only");
            }
            Some(lifted_tracked(&h.y, outputs)?)
        }
        _ => None,
    };
    let y_cost = lifted.as_ref().map_or(&h.y, |(y, _, _)| y);
    let mut cost = stage_costs(&h.u, y_cost, u_target.as_deref(), objective, cost_plant)?;
    cost = cost + s.sum() * opts.penalty;
    let y_all = E::vertcat(&h.y)?;
    let mut xs = vec![h.w.clone(), s.clone()];
    let mut gs = vec![h.g.clone(), y_all + s.clone()];
    if let Some((f, b, weight)) = limits {
        let t = E::sym("t", b.len() * (n + 1), 1)?;
        let mut q = Vec::with_capacity(n + 1);
        for yj in &h.y {
            q.push(f.call(&[yj])?.remove(0));
        }
        cost = cost + t.sum() * *weight;
        gs.push(E::vertcat(&q)? - t.clone());
        xs.push(t);
    }
    if let Some((_, z, rows)) = lifted {
        xs.push(z);
        gs.push(rows);
    }
    let x = E::vertcat(&xs)?;
    let g = E::vertcat(&gs)?;
    let nlp = Nlp {
        x: &x,
        f: &cost,
        g: Some(&g),
        p: Some(&h.p),
    };
    let (cold, warm) = match opts.solver {
        Method::Ipopt => {
            let warm_options = opts.ipopt.clone().merged(&opts.ipopt_warm);
            let mut both = Solver::build(
                opts.backend,
                &nlp,
                &[("mpc_cold", &opts.ipopt), ("mpc_warm", &warm_options)],
            )?;
            let warm = both.pop().expect("two solvers");
            let cold = both.pop().expect("two solvers");
            (cold, warm)
        }
        Method::Qp => {
            // One QP solver for cold and warm steps: the clone shares its memory, so every
            // step after the first hot-starts from the previous step's working set (qpOASES).
            let (plugin, o) = method_options(Method::Qp, &opts.solver_options)?;
            if plugin == "hpipm" {
                // CasADi's HPIPM finds no optimal-control structure in the LTI model's flat QP:
                // it refused the alkylation subspace MPC at construction (P53) and failed every
                // QP of the condensed BSM1 form (48 of 48 steps, P66).
                bail!(QP_HPIPM_REFUSED);
            }
            let qp = NlpSolver::qp("mpc_qp", &plugin, &nlp, &o).map_err(|e| {
                anyhow!("--solver qp (QP solver {plugin}): {e}; the objective must be quadratic or linear in the LTI model's inputs and outputs (tracking MPC always is), otherwise use ipopt")
            })?;
            (Solver::Casadi(qp.clone()), Solver::Casadi(qp))
        }
        Method::Fatrop => {
            let Some(layout) = layout else {
                bail!("--solver fatrop needs a stage structure; use ipopt")
            };
            let (st, _) = staged_nlp(h, layout, objective, cost_plant, opts, limits)?;
            let (_, o) = method_options(Method::Fatrop, &opts.solver_options)?;
            let o = o.set("equality", st.equality.clone());
            let nlp = Nlp {
                x: &st.x,
                f: &st.f,
                g: Some(&st.g),
                p: Some(&h.p),
            };
            let fatrop = NlpSolver::new("mpc_fatrop", "fatrop", &nlp, &o).map_err(|e| {
                // Refused before CasADi (e.g. after HPIPM's BLASFEO from a directory): as it is.
                if let casadi_ffi::Error::Invalid(m) = &e {
                    return anyhow!("--solver fatrop: {m}");
                }
                // CasADi's message on one line, from its last "failed:" on (the reason).
                let e = e.to_string().replace('\n', " ");
                let reason = e.rsplit_once("failed:").map_or(e.as_str(), |(_, r)| r).trim();
                anyhow!("--solver fatrop: structure detection failed on this transcription ({reason}); use ipopt")
            })?;
            (
                Solver::Staged(fatrop.clone(), st.map.clone()),
                Solver::Staged(fatrop, st.map),
            )
        }
        Method::Rti => {
            let (plugin, o) = method_options(Method::Rti, &opts.solver_options)?;
            let settings = RtiSettings {
                compile: opts.compile.clone(),
                ..rti_settings(plugin, o)?
            };
            let rti_cold = settings.cold;
            let rti = match layout {
                Some(layout) => {
                    let (st, res) = staged_nlp(h, layout, objective, cost_plant, opts, limits)?;
                    let nlp = Nlp {
                        x: &st.x,
                        f: &st.f,
                        g: Some(&st.g),
                        p: Some(&h.p),
                    };
                    Rti::new(&nlp, res.as_ref(), Some(st.map), settings)?
                }
                None => {
                    let res = tracking_residuals(&h.u, &h.y, objective)?;
                    Rti::new(&nlp, res.as_ref(), None, settings)?
                }
            };
            let rti = std::rc::Rc::new(rti);
            let cold = match rti_cold {
                ColdStart::Sqp => Solver::Rti(rti.clone()),
                ColdStart::Ipopt => {
                    Solver::build(opts.backend, &nlp, &[("mpc_cold", &opts.ipopt)])?
                        .pop()
                        .expect("one solver")
                }
            };
            (cold, Solver::Rti(rti))
        }
    };
    let fun = crate::crosscheck::nlp_function(&x, &h.p, &cost, &g)?;
    Ok((cold, warm, fun))
}

/// The NLP of [`solvers`] in the stage-wise layout ([`super::stagewise`]): the same objective
/// and constraints on stage-wise symbols, the slacks split by stage; and the tracking
/// objective's residuals on the same symbols ([`tracking_residuals`]).
fn staged_nlp<E: Expr>(
    h: &Symbolic<E>,
    layout: &Layout,
    objective: &Objective,
    cost_plant: &dyn DynPlant,
    opts: &ControllerOptions,
    limits: Option<&(Function, Vec<f64>, f64)>,
) -> Result<(StagedNlp<E>, Option<E>)> {
    let n = h.u.len();
    let ny = h.y[0].rows();
    let st = stagewise::transform(h, layout)?;
    let residuals = tracking_residuals(&st.u, &st.y, objective)?;
    let s: Vec<E> = (0..=n)
        .map(|j| E::sym(&format!("s{j}"), ny, 1))
        .collect::<casadi_ffi::Result<_>>()?;
    let mut cost = stage_costs(&st.u, &st.y, None, objective, cost_plant)?;
    for sj in &s {
        cost = cost + sj.sum() * opts.penalty;
    }
    let lim = match limits {
        Some((f, b, weight)) => {
            let t: Vec<E> = (0..=n)
                .map(|j| E::sym(&format!("t{j}"), b.len(), 1))
                .collect::<casadi_ffi::Result<_>>()?;
            let mut q = Vec::with_capacity(n + 1);
            for yj in &st.y {
                q.push(f.call(&[yj])?.remove(0));
            }
            for tj in &t {
                cost = cost + tj.sum() * *weight;
            }
            Some((t, q, b.len()))
        }
        None => None,
    };
    let nlp = stagewise::assemble(
        &st,
        layout,
        ny,
        &s,
        lim.as_ref()
            .map(|(t, q, nb)| (t.as_slice(), q.as_slice(), *nb)),
        cost,
    )?;
    Ok((nlp, residuals))
}
