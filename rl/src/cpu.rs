//! What the hand-written CPU ops (`fused`, `lstm_op`) share: the element
//! types, a bounds-checked gemm call, and in-place access to a tensor's
//! storage.

use candle_core::{CpuStorage, Layout, Storage, Tensor, WithDType};

use crate::float::Float;

/// The element types the ops run on.
pub(crate) trait Elem: Float + WithDType + 'static {
    /// Wraps `v` as candle storage.
    fn storage(v: Vec<Self>) -> CpuStorage;

    /// A tensor of `shape` owning `v` (no copy), outside the autograd graph.
    fn tensor(v: Vec<Self>, shape: impl Into<candle_core::Shape>) -> Tensor {
        Tensor::from_storage(
            Storage::Cpu(Self::storage(v)),
            shape,
            candle_core::op::BackpropOp::none(),
            false,
        )
    }
}

impl Elem for f32 {
    fn storage(v: Vec<Self>) -> CpuStorage {
        CpuStorage::F32(v)
    }
}

impl Elem for f64 {
    fn storage(v: Vec<Self>) -> CpuStorage {
        CpuStorage::F64(v)
    }
}

/// The contiguous elements a CPU storage and layout describe.
pub(crate) fn slice<'a, T: WithDType>(
    s: &'a CpuStorage,
    l: &Layout,
    what: &str,
) -> candle_core::Result<&'a [T]> {
    let v = s.as_slice::<T>()?;
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&v[a..b]),
        None => candle_core::bail!("{what} must be contiguous"),
    }
}

/// The CPU storage behind a read guard from `Tensor::storage_and_layout`.
pub(crate) fn cpu_storage<'a>(
    guard: &'a candle_core::StorageRef<'_>,
    what: &str,
) -> candle_core::Result<&'a CpuStorage> {
    match &**guard {
        Storage::Cpu(s) => Ok(s),
        _ => candle_core::bail!("{what}: CPU tensors only"),
    }
}

/// `dst (m×n, row-major) = [dst +] a · b` with `a` m×k and `b` k×n given
/// by their (row, column) strides, on gemm (candle's own matrix-product
/// kernels) over the current rayon pool.
pub(crate) fn matmul_into<T: Elem>(
    dst: &mut [T],
    (m, n, k): (usize, usize, usize),
    a: &[T],
    (a_rs, a_cs): (usize, usize),
    b: &[T],
    (b_rs, b_cs): (usize, usize),
    accumulate: bool,
) {
    if m == 0 || n == 0 {
        return;
    }
    // The bounds gemm will touch, so that the unsafe call below stays in them.
    assert!(dst.len() >= m * n, "matmul_into: destination too small");
    if k > 0 {
        assert!(
            (m - 1) * a_rs + (k - 1) * a_cs < a.len(),
            "matmul_into: lhs"
        );
        assert!(
            (k - 1) * b_rs + (n - 1) * b_cs < b.len(),
            "matmul_into: rhs"
        );
    }
    let threads = rayon::current_num_threads();
    let parallelism = if threads > 1 {
        gemm::Parallelism::Rayon(threads)
    } else {
        gemm::Parallelism::None
    };
    // SAFETY: the asserts above keep every index gemm forms inside the three
    // slices; `dst` is exclusively borrowed and does not alias `a` or `b`.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            a.as_ptr(),
            a_cs as isize,
            a_rs as isize,
            b.as_ptr(),
            b_cs as isize,
            b_rs as isize,
            T::ONE,
            T::ONE,
            false,
            false,
            false,
            parallelism,
        )
    }
}
