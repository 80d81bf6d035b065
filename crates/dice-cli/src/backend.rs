//! The compute backend: which Burn backend runs the network (a CPU one, or a GPU
//! through wgpu or CUDA), and how many CPU threads.

use anyhow::{Result, bail};
use burn::tensor::Device;

/// A backend this binary may have been compiled with.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Backend {
    /// burn-flex, Burn 0.22's gemm-based CPU backend (the faster: about 11x in training here).
    Flex,
    /// burn-ndarray, the design card's backend (deprecated by Burn since 0.22).
    Ndarray,
    /// A GPU through wgpu (Vulkan, Metal, DirectX 12 or WebGPU): the adapter wgpu
    /// prefers, or `CUBECL_WGPU_DEFAULT_DEVICE` (cargo feature `wgpu`).
    Wgpu,
    /// An NVIDIA GPU through CUDA: the first one `CUDA_VISIBLE_DEVICES` leaves visible
    /// (cargo feature `cuda`).
    Cuda,
}

/// Sets the thread count (0: one per core) and returns the device.
pub fn device(backend: Backend, threads: usize) -> Result<Device> {
    if threads > 0 {
        // Both CPU backends run on rayon's global pool; it can be set only once.
        let _ = rayon::ThreadPoolBuilder::new().num_threads(threads).build_global();
    }
    match backend {
        #[cfg(feature = "flex")]
        Backend::Flex => Ok(Device::flex()),
        #[cfg(feature = "ndarray")]
        #[allow(deprecated)]
        Backend::Ndarray => Ok(Device::ndarray()),
        #[cfg(feature = "wgpu")]
        Backend::Wgpu => Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)),
        #[cfg(feature = "cuda")]
        Backend::Cuda => Ok(Device::cuda(0)),
        #[allow(unreachable_patterns)]
        other => bail!(
            "this dice was built without the {other:?} backend (cargo feature `{}`)",
            format!("{other:?}").to_lowercase()
        ),
    }
}
