//! The patched rapier factors each multibody's mass matrix with its own
//! Cholesky (`vendor/rapier3d/src/dynamics/joint/multibody_joint/mass_factor.rs`,
//! PDWLAB_PATCH.md item 8). These check its solves against nalgebra's LU,
//! the factorisation it replaced, on the sizes a robot has and around the
//! four-row chunk boundaries.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::dynamics::MassMatrixFactor;
use rapier3d::na::{DMatrix, LU};

/// A random symmetric positive definite matrix, as ill-conditioned as a
/// robot's (armature-sized diagonal entries beside the base's mass).
fn spd(n: usize, rng: &mut ChaCha8Rng) -> DMatrix<f32> {
    let a = DMatrix::from_fn(n, n, |_, _| rng.random_range(-1.0f32..1.0));
    let mut m = &a * a.transpose();
    for i in 0..n {
        m[(i, i)] += 0.01 + if i < 6 { 30.0 } else { 0.0 };
    }
    m
}

fn rel_err(x: &DMatrix<f32>, y: &DMatrix<f32>) -> f32 {
    (x - y).amax() / y.amax().max(1e-12)
}

#[test]
fn cholesky_solves_match_lu() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for n in [1, 2, 3, 4, 5, 8, 9, 12, 13, 29, 35, 36, 37, 64, 70] {
        let m = spd(n, &mut rng);
        let mut f = MassMatrixFactor::default();
        f.refactor(&m, n);
        let b = DMatrix::from_fn(n, 3, |_, _| rng.random_range(-1.0f32..1.0));
        let mut x = b.clone();
        assert!(f.solve_mut(&mut x));
        let mut y = b.clone();
        assert!(LU::new(m.clone()).solve_mut(&mut y));
        let err = rel_err(&x, &y);
        assert!(err < 1e-3, "n = {n}: Cholesky and LU differ by {err}");
        // And it solves the system it was given.
        let residual = rel_err(&(&m * &x), &b);
        assert!(residual < 1e-3, "n = {n}: residual {residual}");
    }
}

#[test]
fn leading_block_and_strided_right_hand_sides() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    // The factor of the leading 10 × 10 block of a 12 × 12 matrix (the
    // kinematic DoFs of a multibody sit in the last rows).
    let m = spd(12, &mut rng);
    let mut f = MassMatrixFactor::default();
    f.refactor(&m, 10);
    let lead = m.view((0, 0), (10, 10)).into_owned();
    // A right-hand side every other row of a longer column (row stride 2).
    let mut storage = DMatrix::from_fn(20, 1, |_, _| rng.random_range(-1.0f32..1.0));
    let b = DMatrix::from_fn(10, 1, |i, _| storage[(2 * i, 0)]);
    assert!(f.solve_mut(&mut storage.rows_with_step_mut(0, 10, 1)));
    let x = DMatrix::from_fn(10, 1, |i, _| storage[(2 * i, 0)]);
    let residual = rel_err(&(&lead * &x), &b);
    assert!(residual < 1e-3, "strided residual {residual}");
    // Refactoring reuses the buffers for another size.
    let m = spd(5, &mut rng);
    f.refactor(&m, 5);
    let b = DMatrix::from_fn(5, 1, |_, _| rng.random_range(-1.0f32..1.0));
    let mut x = b.clone();
    assert!(f.solve_mut(&mut x));
    assert!(rel_err(&(&m * &x), &b) < 1e-3);
}

#[test]
fn matrices_that_are_not_positive_definite_take_lu() {
    // Symmetric but indefinite: Cholesky's second pivot is negative, and the
    // factor falls back to LU, which still solves it.
    let m = DMatrix::from_row_slice(3, 3, &[2.0f32, 1.0, 0.0, 1.0, -3.0, 0.5, 0.0, 0.5, 1.0]);
    let mut f = MassMatrixFactor::default();
    f.refactor(&m, 3);
    let b = DMatrix::from_row_slice(3, 1, &[1.0f32, -2.0, 0.5]);
    let mut x = b.clone();
    assert!(f.solve_mut(&mut x));
    assert!(rel_err(&(&m * &x), &b) < 1e-5);
    // Singular: LU reports it, as it did before the patch.
    let m = DMatrix::<f32>::zeros(2, 2);
    f.refactor(&m, 2);
    let mut x = DMatrix::from_row_slice(2, 1, &[1.0f32, 1.0]);
    assert!(!f.solve_mut(&mut x));
}

#[test]
fn columns_solved_together_are_bit_for_bit_columns_solved_alone() {
    // PDWLAB_PATCH.md item 14: the factor interleaves up to eight columns
    // of a right-hand side (a link's six spatial Jacobian rows at once),
    // and each must come out exactly as a solve of that column on its own,
    // or the simulation would change with how many rows it solves at once.
    // Eleven columns: a group of eight and one of three.
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    for n in [1, 3, 4, 5, 12, 18, 35, 37, 64, 70] {
        let m = spd(n, &mut rng);
        let mut f = MassMatrixFactor::default();
        f.refactor(&m, n);
        let b = DMatrix::from_fn(n, 11, |_, _| rng.random_range(-1.0f32..1.0));
        let mut together = b.clone();
        assert!(f.solve_mut(&mut together));
        for c in 0..b.ncols() {
            let mut alone = b.column(c).into_owned();
            assert!(f.solve_mut(&mut alone));
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(
                bits(together.column(c).as_slice()),
                bits(alone.as_slice()),
                "n = {n}, column {c}"
            );
        }
        assert!(rel_err(&(&m * &together), &b) < 1e-3, "n = {n}: residual");
        // A view whose columns are not contiguous with each other (the
        // leading rows of a taller matrix) solves the same.
        let mut tall = DMatrix::from_fn(n + 3, 11, |i, j| if i < n { b[(i, j)] } else { 9.0 });
        assert!(f.solve_mut(&mut tall.rows_mut(0, n)));
        assert_eq!(tall.rows(0, n).into_owned(), together, "n = {n}: view");
        assert!(
            tall.rows(n, 3).iter().all(|&x| x == 9.0),
            "n = {n}: rows below the view"
        );
    }
}
