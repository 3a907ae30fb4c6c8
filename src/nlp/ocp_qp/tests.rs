//! Tests of the stage-wise QP in HPIPM's OCP form (small QPs by hand).
use super::*;

/// Stage 0 [u0, d0], stage 1 [X1, u1, d1], stage 2 [X2] (the variables 0..6); rows 0 and
/// 2 collocation residuals, 1 and 3 gaps, 4 an inequality.
fn three_stage_map() -> StageMap {
    StageMap {
        x_src: (0..6).collect(),
        x_copy: vec![false, false, true, false, false, true],
        g_src: vec![Some(0), None, Some(1), None, Some(2)],
        nx_flat: 6,
        ng_flat: 3,
        stages: vec![0..2, 2..5, 5..6],
        free: vec![true, false, false, true, false, false],
        equality: vec![true, true, true, true, false],
    }
}

/// The QP data on [`three_stage_map`]: the Jacobian's pattern and values (the first gap row
/// with the coefficients `gap` on d0 and X1, every other entry +-1), one Hessian block per
/// variable with the curvatures `hd` (the zero ones raised to 1e-6, as RTI's convexification
/// does).
struct ThreeStage {
    jac: Vec<(usize, usize)>,
    vals: Vec<f64>,
    blocks: Vec<Vec<usize>>,
    mats: Vec<(Vec<usize>, Mat)>,
    hd: [f64; 6],
}

fn three_stage(gap: (f64, f64)) -> ThreeStage {
    let jac_t = [
        (0, 0, -1.0),
        (0, 1, 1.0),
        (1, 1, gap.0),
        (1, 2, gap.1),
        (2, 2, -1.0),
        (2, 3, -1.0),
        (2, 4, 1.0),
        (3, 4, -1.0),
        (3, 5, 1.0),
        (4, 2, 1.0),
        (4, 3, 1.0),
    ];
    let jac = jac_t.iter().map(|&(r, c, _)| (r, c)).collect();
    let vals = jac_t.iter().map(|t| t.2).collect();
    let blocks: Vec<Vec<usize>> = (0..6).map(|v| vec![v]).collect();
    let hd = [1.0, 1e-6, 1e-6, 1.0, 1e-6, 1.0];
    let mats = blocks
        .iter()
        .map(|b| (b.clone(), Mat::from_element(1, 1, hd[b[0]])))
        .collect();
    ThreeStage {
        jac,
        vals,
        blocks,
        mats,
        hd,
    }
}

/// HPIPM with tight tolerances and `inf` as the controller sets it (with CasADi's default
/// 1e8 HPIPM stops at its iteration limit on these QPs).
fn tight_hpipm() -> Options {
    let tight = Options::new()
        .set("res_g_max", 1e-10)
        .set("res_b_max", 1e-10)
        .set("res_d_max", 1e-10)
        .set("res_m_max", 1e-10)
        .set("iter_max", 200);
    Options::new().set("inf", 1e4).set("hpipm", tight)
}

/// The bounds of collocation points that the next stage copies, d0 <= 0.15 and
/// d1 <= 0.4, on the map of [`stage_permutation_by_hand`] with the first gap scaled,
/// 2 X1 - 4 d0 = 0 (X1 = 2 u0): moved onto X1's and X2's boxes or kept as general rows,
/// the same QP. By hand (objective 1/2 u0^2 + 1/2 u1^2 + 1/2 (X2 - 1)^2, X2 = 2 u0 + u1):
/// X2 <= 0.4 and u0 <= 0.15 are active, u0 = 0.15, u1 = 0.1, with multipliers 0.05 (d0)
/// and 0.5 (d1): dF/du1 = u1 + X2 - 1 = -0.5, dF/du0 = u0 + 2 (X2 - 1) = -1.05, which is
/// -2 * 0.5 - 0.05. HPIPM's ng: (0, 1, 0) moved against (1, 2, 0) as rows. The hand values
/// to 1e-5: they are of the unregularised QP, which the 1e-6 curvatures move by about 1e-7.
#[test]
fn a_copied_points_bound_moves_to_the_state_box() {
    let map = three_stage_map();
    let ThreeStage {
        jac,
        vals,
        blocks,
        mats,
        hd: _,
    } = three_stage((-4.0, 2.0));
    let bounded = [false, true, false, false, true, false];
    let (ninf, inf) = (f64::NEG_INFINITY, f64::INFINITY);
    let lbx = [ninf; 6];
    let ubx = [inf, 0.15, inf, inf, 0.4, inf];
    let (lbg, ubg) = ([0.0, 0.0, 0.0, 0.0, ninf], [0.0, 0.0, 0.0, 0.0, 0.5]);
    let grad = [0.0, 0.0, 0.0, 0.0, 0.0, -1.0];
    let solve = |moving: bool| {
        let qp = StageQp::new(&map, &jac, &blocks, &bounded, &tight_hpipm(), moving).unwrap();
        let f = qp.factor(&vals, &mats, None).unwrap();
        let sol = qp
            .solve(&f, &[0.0; 6], &[0.0; 5], &grad, (&lbx, &ubx), (&lbg, &ubg))
            .unwrap();
        assert!(sol.status.is_success(), "{:?}", sol.status);
        (qp.dims(), sol)
    };
    let (dims, moved) = solve(true);
    assert_eq!(dims, vec![(0, 1, 0), (1, 1, 1), (1, 0, 0)]);
    let (dims, rows) = solve(false);
    assert_eq!(dims, vec![(0, 1, 1), (1, 1, 2), (1, 0, 0)]);
    let want_x = [0.15, 0.15, 0.3, 0.1, 0.4, 0.4];
    for (a, b) in moved.x.iter().zip(want_x) {
        assert!((a - b).abs() < 1e-5, "x {:?}", moved.x);
    }
    let want_lx = [0.0, 0.05, 0.0, 0.0, 0.5, 0.0];
    for (a, b) in moved.lam_x.iter().zip(want_lx) {
        assert!((a - b).abs() < 1e-5, "lam_x {:?}", moved.lam_x);
    }
    // Two interior-point solves of two forms of one QP: the multipliers to 1e-7 (2e-8 apart
    // when written).
    let same = |moved: &NlpSolution, rows: &NlpSolution| {
        for (name, a, b) in [
            ("x", &moved.x, &rows.x),
            ("lam_x", &moved.lam_x, &rows.lam_x),
            ("lam_g", &moved.lam_g, &rows.lam_g),
        ] {
            for (u, v) in a.iter().zip(b.iter()) {
                assert!((u - v).abs() < 1e-7, "{name}: moved {a:?} rows {b:?}");
            }
        }
    };
    same(&moved, &rows);
    // Away from x = 0: the first gap 3 d0 + 2 X1 (a = -2/3 < 0, d0's lower bound becomes an
    // upper bound on dX1), nonzero x and residuals g, d0 >= 0.25 and d1 <= 0.3 active. The
    // reference: qpOASES on the unpermuted six-variable QP through CasADi-Python (the same
    // H, A, bounds), computed when written: dx = (0.06, 0.05, -0.065, -0.005, -0.1, -0.1),
    // lam_x = (0, -0.2025, 0, 0, 1.205, 0), lam_g = (0.36, -0.0525, -0.105, 1.1, 0).
    let vals = three_stage((3.0, 2.0)).vals;
    let x = [0.1, 0.2, -0.3, 0.05, 0.4, 0.1];
    let g = [0.01, -0.02, 0.03, 0.0, 0.2];
    let grad = [0.3, 0.0, 0.0, -0.1, 0.0, -1.0];
    let mut lbx = [ninf; 6];
    lbx[1] = 0.25;
    let ubx = [inf, inf, inf, inf, 0.3, inf];
    let solve = |moving: bool| {
        let qp = StageQp::new(&map, &jac, &blocks, &bounded, &tight_hpipm(), moving).unwrap();
        let f = qp.factor(&vals, &mats, None).unwrap();
        let sol = qp
            .solve(&f, &x, &g, &grad, (&lbx, &ubx), (&lbg, &ubg))
            .unwrap();
        assert!(sol.status.is_success(), "{:?}", sol.status);
        sol
    };
    let (moved, rows) = (solve(true), solve(false));
    same(&moved, &rows);
    let want = [
        (
            &moved.x,
            [0.06, 0.05, -0.065, -0.005, -0.1, -0.1].as_slice(),
        ),
        (&moved.lam_x, &[0.0, -0.2025, 0.0, 0.0, 1.205, 0.0]),
        (&moved.lam_g, &[0.36, -0.0525, -0.105, 1.1, 0.0]),
    ];
    for (got, w) in want {
        for (a, b) in got.iter().zip(w) {
            assert!((a - b).abs() < 1e-5, "{got:?} against {w:?}");
        }
    }
}

/// Three stages by hand: stage 0 [u0, d0], stage 1 [X1, u1, d1], stage 2 [X2]; rows
/// d0 - u0 = 0 (residual), X1 - d0 = 0 (gap), d1 - X1 - u1 = 0 (residual), X2 - d1 = 0
/// (gap), X1 + u1 <= 0.5; objective 1/2 u0^2 + 1/2 u1^2 + 1/2 (X2 - 1)^2 at x = 0.
/// By hand: X2 = u0 + u1 and X1 + u1 = u0 + u1 <= 0.5 is active (unconstrained 2/3), so
/// u0 = u1 = 1/4, d0 = X1 = 1/4, d1 = X2 = 1/2; stationarity grad f + J' lam = 0 gives
/// lam = (1/4, 1/4, 1/2, 1/2, 1/4). HPIPM dimensions: nx (0, 1, 1), nu (1, 1, 0), ng
/// (0, 1, 0). PIQP on the unpermuted six-variable QP (the same 1e-6 curvatures) gives the
/// same to 1e-8.
#[test]
fn stage_permutation_by_hand() {
    let map = three_stage_map();
    let ThreeStage {
        jac,
        vals,
        blocks,
        mats,
        hd,
    } = three_stage((-1.0, 1.0));
    let opts = tight_hpipm();
    let qp = StageQp::new(&map, &jac, &blocks, &[false; 6], &opts, true).unwrap();
    assert_eq!(qp.dims(), vec![(0, 1, 0), (1, 1, 1), (1, 0, 0)]);
    let f = qp.factor(&vals, &mats, None).unwrap();
    let grad = [0.0, 0.0, 0.0, 0.0, 0.0, -1.0];
    let (ninf, inf) = (f64::NEG_INFINITY, f64::INFINITY);
    let lbg = [0.0, 0.0, 0.0, 0.0, ninf];
    let ubg = [0.0, 0.0, 0.0, 0.0, 0.5];
    let sol = qp
        .solve(&f, &[0.0; 6], &[0.0; 5], &grad, (&[], &[]), (&lbg, &ubg))
        .unwrap();
    assert!(sol.status.is_success(), "{:?}", sol.status);
    let want_x = [0.25, 0.25, 0.25, 0.25, 0.5, 0.5];
    let want_l = [0.25, 0.25, 0.5, 0.5, 0.25];
    // The hand solution is of the unregularised QP: 1e-5 (the 1e-6 curvatures move it).
    for (a, b) in sol.x.iter().zip(want_x) {
        assert!((a - b).abs() < 1e-5, "x {:?}", sol.x);
    }
    for (a, b) in sol.lam_g.iter().zip(want_l) {
        assert!((a - b).abs() < 1e-5, "lam_g {:?}", sol.lam_g);
    }
    // The unpermuted QP by PIQP.
    let diag: Vec<(usize, usize)> = (0..6).map(|i| (i, i)).collect();
    let (hsp, _) = Sparsity::from_triplets(6, 6, &diag);
    let (asp, order) = Sparsity::from_triplets(5, 6, &jac);
    let mut a = vec![0.0; asp.nnz()];
    for (k, &o) in order.iter().enumerate() {
        a[o] = vals[k];
    }
    let piqp = Conic::new(
        "full",
        "piqp",
        &hsp,
        &asp,
        &Options::new().set(
            "piqp",
            Options::new()
                .set("eps_abs", 1e-11)
                .set("eps_rel", 1e-12)
                .set("verbose", false),
        ),
    )
    .unwrap();
    let full = piqp
        .solve(&ConicInput {
            h: &hd,
            g: &grad,
            a: &a,
            lba: &lbg,
            uba: &ubg,
            lbx: &[ninf; 6],
            ubx: &[inf; 6],
            ..Default::default()
        })
        .unwrap();
    for (a, b) in sol.x.iter().zip(&full.x) {
        assert!(
            (a - b).abs() < 1e-8,
            "HPIPM {:?} vs PIQP {:?}",
            sol.x,
            full.x
        );
    }
    for (a, b) in sol.lam_g.iter().zip(&full.lam_g) {
        assert!(
            (a - b).abs() < 1e-8,
            "HPIPM {:?} vs PIQP {:?}",
            sol.lam_g,
            full.lam_g
        );
    }
}

/// Each stage's reduced Hessian as HPIPM gets it (the nonzeros in `new`'s order).
fn reduced_hessians(qp: &StageQp, f: &StageFactors) -> Vec<Mat> {
    let mut idx = 0;
    qp.stages
        .iter()
        .map(|s| {
            let nk = s.red.len();
            let mut m = Mat::zeros(nk, nk);
            for j in 0..nk {
                for i in 0..nk {
                    m[(i, j)] = f.h_nz[qp.h_order[idx]];
                    idx += 1;
                }
            }
            m
        })
        .collect()
}

/// Two stages: stage 0 the inputs `nu` then one collocation variable d, stage 1 the state
/// copy X1; rows d - sum(u) = 0 (residual) and X1 - d = 0 (gap); one Hessian block per
/// stage. Solved at x = 0 with tight HPIPM tolerances.
fn two_stage(nu: usize) -> (StageQp, Vec<f64>, Vec<Vec<usize>>) {
    let n = nu + 2;
    let map = StageMap {
        x_src: (0..n).collect(),
        x_copy: (0..n).map(|v| v == nu + 1).collect(),
        g_src: vec![Some(0), None],
        nx_flat: n,
        ng_flat: 1,
        stages: vec![0..nu + 1, nu + 1..n],
        free: (0..n).map(|v| v < nu).collect(),
        equality: vec![true, true],
    };
    let mut jac_t: Vec<(usize, usize, f64)> = (0..nu).map(|v| (0, v, -1.0)).collect();
    jac_t.extend([(0, nu, 1.0), (1, nu, -1.0), (1, nu + 1, 1.0)]);
    let jac: Vec<(usize, usize)> = jac_t.iter().map(|&(r, c, _)| (r, c)).collect();
    let vals = jac_t.iter().map(|t| t.2).collect();
    let blocks = vec![(0..=nu).collect(), vec![nu + 1]];
    let qp = StageQp::new(&map, &jac, &blocks, &vec![false; n], &tight_hpipm(), true).unwrap();
    (qp, vals, blocks)
}

fn solve_two_stage(qp: &StageQp, f: &StageFactors, grad: &[f64]) -> NlpSolution {
    let n = grad.len();
    let sol = qp
        .solve(
            f,
            &vec![0.0; n],
            &[0.0; 2],
            grad,
            (&[], &[]),
            (&[0.0; 2], &[0.0; 2]),
        )
        .unwrap();
    assert!(sol.status.is_success(), "{:?}", sol.status);
    sol
}

/// Full Hessian indefinite, reduced one positive definite. Stage 0 [u, d] with
/// H_0 = diag(1, -1/2) (eigenvalue -1/2), d = u: T = [1; 1], T' H_0 T = 1/2 > 0, so the
/// reduced route leaves it as it is; stage 1 H_1 = [1]. With grad = (-1, 0, 0) the QP
/// min 1/4 u^2 + 1/2 u^2 - u has u = d = X1 = 2/3 and, from grad + H dx + J' lam = 0,
/// lam = (u - 1, -X1) = (-1/3, -2/3) (the d row: -1/3 - 1/3 + 2/3 = 0): the NLP's own QP.
/// The full route projects H_0 to diag(1, 1e-6) first: reduced 1 + 1e-6, u = 1 / (2 + 1e-6).
#[test]
fn reduced_convexification_keeps_a_positive_definite_reduced_hessian() {
    let (qp, vals, blocks) = two_stage(1);
    let raw = [
        Mat::from_row_slice(2, 2, &[1.0, 0.0, 0.0, -0.5]),
        Mat::from_element(1, 1, 1.0),
    ];
    let grad = [-1.0, 0.0, 0.0];
    let mats: Vec<(Vec<usize>, Mat)> = blocks.iter().cloned().zip(raw.clone()).collect();
    let f = qp
        .factor(&vals, &mats, Some((Convexify::Project, 1e-6)))
        .unwrap();
    let hr = reduced_hessians(&qp, &f);
    assert!((hr[0][(0, 0)] - 0.5).abs() < 1e-14, "{}", hr[0]);
    assert!((hr[1][(0, 0)] - 1.0).abs() < 1e-14, "{}", hr[1]);
    let sol = solve_two_stage(&qp, &f, &grad);
    for (a, b) in sol.x.iter().zip([2.0 / 3.0; 3]) {
        assert!((a - b).abs() < 1e-8, "x {:?}", sol.x);
    }
    for (a, b) in sol.lam_g.iter().zip([-1.0 / 3.0, -2.0 / 3.0]) {
        assert!((a - b).abs() < 1e-8, "lam_g {:?}", sol.lam_g);
    }
    // The full route: the blocks convexified before the elimination.
    let full: Vec<(Vec<usize>, Mat)> = blocks
        .iter()
        .cloned()
        .zip(raw.iter().map(|m| convexify(m, Convexify::Project, 1e-6)))
        .collect();
    let f = qp.factor(&vals, &full, None).unwrap();
    let hr = reduced_hessians(&qp, &f);
    assert!((hr[0][(0, 0)] - (1.0 + 1e-6)).abs() < 1e-14, "{}", hr[0]);
    let sol = solve_two_stage(&qp, &f, &grad);
    assert!(
        (sol.x[0] - 1.0 / (2.0 + 1e-6)).abs() < 1e-8,
        "x {:?}",
        sol.x
    );
}

/// Reduced Hessian indefinite. Stage 0 [ua, ub, d] with H_0 = diag(1, 1, -1) and
/// d = ua + ub: T = [I; 1 1], T' H_0 T = I - [1 1; 1 1] = [0 -1; -1 0], eigenvalues -1
/// ((1, 1)/sqrt 2) and 1 ((1, -1)/sqrt 2). Projected to min_eig 1e-6:
/// 1 ww' + 1e-6 vv' = [1/2 + e, -1/2 + e; -1/2 + e, 1/2 + e] (e = 5e-7), eigenvalues 1
/// and 1e-6. With H_1 = [1] (X1 = ua + ub) and grad = (-1, 0, 0, 0) the reduced QP has the
/// Hessian [3/2 + e, 1/2 + e; 1/2 + e, 3/2 + e] and gradient (-1, 0): by Cramer's rule
/// ua = (3/2 + e) / (2 + 2e), ub = -(1/2 + e) / (2 + 2e). The multipliers satisfy the full
/// QP's stationarity with H~ = H + S' Delta S, Delta = Hr~ - Hr on (ua, ub) only (the
/// module header's algebra).
#[test]
fn reduced_convexification_clips_an_indefinite_reduced_hessian() {
    let (qp, vals, blocks) = two_stage(2);
    let h0 = Mat::from_diagonal(&nalgebra::DVector::from_vec(vec![1.0, 1.0, -1.0]));
    let raw = [h0.clone(), Mat::from_element(1, 1, 1.0)];
    let mats: Vec<(Vec<usize>, Mat)> = blocks.iter().cloned().zip(raw.clone()).collect();
    let f = qp
        .factor(&vals, &mats, Some((Convexify::Project, 1e-6)))
        .unwrap();
    let hr = reduced_hessians(&qp, &f);
    let e = 5e-7;
    let want = Mat::from_row_slice(2, 2, &[0.5 + e, -0.5 + e, -0.5 + e, 0.5 + e]);
    assert!((&hr[0] - &want).amax() < 1e-12, "{}", hr[0]);
    let mut eig: Vec<f64> = hr[0]
        .clone()
        .symmetric_eigenvalues()
        .iter()
        .copied()
        .collect();
    eig.sort_by(f64::total_cmp);
    assert!(
        (eig[0] - 1e-6).abs() < 1e-12 && (eig[1] - 1.0).abs() < 1e-12,
        "{eig:?}"
    );
    let grad = [-1.0, 0.0, 0.0, 0.0];
    let sol = solve_two_stage(&qp, &f, &grad);
    let (ua, ub) = ((1.5 + e) / (2.0 + 2.0 * e), -(0.5 + e) / (2.0 + 2.0 * e));
    let want_x = [ua, ub, ua + ub, ua + ub];
    for (a, b) in sol.x.iter().zip(want_x) {
        assert!((a - b).abs() < 1e-8, "x {:?} vs {want_x:?}", sol.x);
    }
    // Stationarity of the full QP with H~: grad + H~ dx + J' lam_g = 0 in every variable.
    let mut ht = Mat::zeros(4, 4);
    ht.view_mut((0, 0), (3, 3)).copy_from(&h0);
    ht[(3, 3)] = 1.0;
    let delta = &want - Mat::from_row_slice(2, 2, &[0.0, -1.0, -1.0, 0.0]);
    let mut hd = ht.view_mut((0, 0), (2, 2));
    hd += &delta;
    let j = Mat::from_row_slice(2, 4, &[-1.0, -1.0, 1.0, 0.0, 0.0, 0.0, -1.0, 1.0]);
    let dx = nalgebra::DVector::from_column_slice(&sol.x);
    let lam = nalgebra::DVector::from_column_slice(&sol.lam_g);
    let res = &ht * dx + nalgebra::DVector::from_column_slice(&grad) + j.transpose() * lam;
    assert!(res.amax() < 1e-8, "stationarity {res}");
    // The full route clips H_0 to diag(1, 1, 1e-6) instead: reduced I + 1e-6 [1 1; 1 1].
    let full: Vec<(Vec<usize>, Mat)> = blocks
        .iter()
        .cloned()
        .zip(raw.iter().map(|m| convexify(m, Convexify::Project, 1e-6)))
        .collect();
    let f = qp.factor(&vals, &full, None).unwrap();
    let hr = reduced_hessians(&qp, &f);
    let want = Mat::from_row_slice(2, 2, &[1.0 + 1e-6, 1e-6, 1e-6, 1.0 + 1e-6]);
    assert!((&hr[0] - &want).amax() < 1e-12, "{}", hr[0]);
}
