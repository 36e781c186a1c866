//! Finding and opening a GPU: list the adapters, tell whether a hardware GPU is present, and open
//! a device on the best one (hardware first, then a software adapter such as Mesa's lavapipe).
//! Never falls back silently: when neither kind exists the error says how to install one.

use crate::fluid::FluidError;
use std::sync::{Arc, Mutex};

/// What the user needs to know about an adapter (also written as HDF5 attributes).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AdapterSummary {
    pub name: String,
    /// "vulkan", "metal", ...
    pub backend: String,
    /// "DiscreteGpu", "IntegratedGpu", "Cpu", ...
    pub device_type: String,
    pub driver: String,
    pub driver_info: String,
    /// Whether it is a software rasteriser running on the CPU (lavapipe reports DeviceType::Cpu).
    pub software: bool,
    /// Whether it is a real GPU (discrete, integrated or virtual).
    pub hardware: bool,
}

impl AdapterSummary {
    fn of(info: &wgpu::AdapterInfo) -> Self {
        Self {
            name: info.name.clone(),
            backend: info.backend.to_str().to_string(),
            device_type: format!("{:?}", info.device_type),
            driver: info.driver.clone(),
            driver_info: info.driver_info.clone(),
            software: is_software(info.device_type),
            hardware: is_hardware(info.device_type),
        }
    }
}

impl std::fmt::Display for AdapterSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} ({}, {}, {} {})",
            self.name, self.backend, self.device_type, self.driver, self.driver_info
        )
    }
}

fn is_software(t: wgpu::DeviceType) -> bool {
    matches!(t, wgpu::DeviceType::Cpu)
}

fn is_hardware(t: wgpu::DeviceType) -> bool {
    matches!(
        t,
        wgpu::DeviceType::DiscreteGpu
            | wgpu::DeviceType::IntegratedGpu
            | wgpu::DeviceType::VirtualGpu
    )
}

/// The message of every "no adapter" error: what to install.
pub const INSTALL_HINT: &str = "no GPU adapter found: install a Vulkan driver for your GPU, or the software adapter \
     lavapipe (Debian/Ubuntu: `apt-get install mesa-vulkan-drivers libvulkan1`), or use --backend cpu";

fn instance() -> wgpu::Instance {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
    desc.backends &= wgpu::Backends::VULKAN;
    if desc.backends.is_empty() {
        desc.backends = wgpu::Backends::VULKAN;
    }
    wgpu::Instance::new(desc)
}

/// Every adapter wgpu can see.
pub fn list_adapters() -> Vec<AdapterSummary> {
    let inst = instance();
    pollster::block_on(inst.enumerate_adapters(wgpu::Backends::all()))
        .iter()
        .map(|a| AdapterSummary::of(&a.get_info()))
        .collect()
}

/// Whether a hardware GPU is present (what `--backend auto` asks before preferring the GPU).
pub fn hardware_gpu_present() -> bool {
    list_adapters().iter().any(|a| a.hardware)
}

/// An open device: the adapter, its own limits, device and queue, and the first uncaptured GPU
/// error (reported by the next call of the backend rather than panicking in a callback).
/// Clones share the device, so several lattices can live on one device.
#[derive(Clone)]
pub struct GpuDevice {
    pub(crate) adapter: AdapterSummary,
    pub(crate) limits: wgpu::Limits,
    pub(crate) device: wgpu::Device,
    pub(crate) queue: wgpu::Queue,
    pub(crate) error: Arc<Mutex<Option<String>>>,
    /// Waits of the host on this device, by cause (shared by the clones of the device).
    pub(crate) waits: Arc<WaitCounters>,
    /// Whether the device was opened with `shader-f16` (16-bit population storage).
    pub(crate) shader_f16: bool,
}

/// Counters behind [`crate::fluid::HostWaits`].
#[derive(Default)]
pub(crate) struct WaitCounters {
    pub(crate) drains: std::sync::atomic::AtomicU64,
    pub(crate) exchanges: std::sync::atomic::AtomicU64,
    pub(crate) throttles: std::sync::atomic::AtomicU64,
    /// Nanoseconds spent in all of them.
    pub(crate) nanos: std::sync::atomic::AtomicU64,
}

impl WaitCounters {
    pub(crate) fn count(counter: &std::sync::atomic::AtomicU64) {
        counter.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    }

    pub(crate) fn read(&self) -> crate::fluid::HostWaits {
        use std::sync::atomic::Ordering::Relaxed;
        crate::fluid::HostWaits {
            drains: self.drains.load(Relaxed),
            exchanges: self.exchanges.load(Relaxed),
            throttles: self.throttles.load(Relaxed),
            waited: std::time::Duration::from_nanos(self.nanos.load(Relaxed)),
        }
    }
}

impl GpuDevice {
    /// Opens the best adapter: a hardware GPU if there is one, else a software adapter, else fails
    /// with [`INSTALL_HINT`].
    pub fn open() -> Result<Self, FluidError> {
        let inst = instance();
        let adapters = pollster::block_on(inst.enumerate_adapters(wgpu::Backends::all()));
        let rank = |a: &wgpu::Adapter| {
            let t = a.get_info().device_type;
            if matches!(t, wgpu::DeviceType::DiscreteGpu) {
                0
            } else if is_hardware(t) {
                1
            } else if is_software(t) {
                2
            } else {
                3
            }
        };
        let adapter = adapters
            .into_iter()
            .filter(|a| rank(a) < 3)
            .min_by_key(rank)
            .ok_or_else(|| FluidError::NoAdapter(INSTALL_HINT.into()))?;
        Self::from_adapter(adapter)
    }

    fn from_adapter(adapter: wgpu::Adapter) -> Result<Self, FluidError> {
        let info = adapter.get_info();
        // The adapter's own limits: the defaults would cap storage bindings far below what real GPUs
        // (and lavapipe's 128 MiB) allow.
        let limits = adapter.limits();
        // 16-bit storage of the populations needs it; asked for whenever the adapter has it.
        let shader_f16 = adapter.features().contains(wgpu::Features::SHADER_F16);
        let desc = wgpu::DeviceDescriptor {
            label: Some("ciliasim fluid"),
            required_features: if shader_f16 {
                wgpu::Features::SHADER_F16
            } else {
                wgpu::Features::empty()
            },
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        };
        let (device, queue) = pollster::block_on(adapter.request_device(&desc)).map_err(|e| {
            FluidError::Gpu(format!("could not open a device on {}: {e}", info.name))
        })?;
        let error = Arc::new(Mutex::new(None::<String>));
        let sink = error.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            let mut slot = sink
                .lock()
                .expect("the GPU error slot should not be poisoned");
            if slot.is_none() {
                *slot = Some(e.to_string());
            }
        }));
        Ok(Self {
            adapter: AdapterSummary::of(&info),
            limits,
            device,
            queue,
            error,
            waits: Arc::default(),
            shader_f16,
        })
    }

    /// Whether 16-bit population storage can run on this device.
    pub fn has_shader_f16(&self) -> bool {
        self.shader_f16
    }

    pub fn adapter(&self) -> &AdapterSummary {
        &self.adapter
    }

    /// The adapter's own limits, which the device was opened with.
    pub fn limits(&self) -> &wgpu::Limits {
        &self.limits
    }

    /// Turns the first uncaptured GPU error since the last check into a [`FluidError::Gpu`].
    pub(crate) fn check(&self) -> Result<(), FluidError> {
        match self
            .error
            .lock()
            .expect("the GPU error slot should not be poisoned")
            .take()
        {
            Some(e) => Err(FluidError::Gpu(e)),
            None => Ok(()),
        }
    }

    /// Blocks until all submitted work is done.
    pub(crate) fn wait(&self) -> Result<(), FluidError> {
        self.poll_waiting(&self.waits.drains, wgpu::PollType::wait_indefinitely())
            .map_err(|e| FluidError::Gpu(format!("waiting for the GPU failed: {e}")))?;
        self.check()
    }

    /// Every wait of the host on this device: polls it with `poll`, counting the wait in
    /// `cause` (one of `self.waits`' counters) and adding its time to theirs.
    pub(crate) fn poll_waiting(
        &self,
        cause: &std::sync::atomic::AtomicU64,
        poll: wgpu::PollType,
    ) -> Result<wgpu::PollStatus, wgpu::PollError> {
        WaitCounters::count(cause);
        let start = std::time::Instant::now();
        let polled = self.device.poll(poll);
        let nanos = u64::try_from(start.elapsed().as_nanos()).unwrap_or(u64::MAX);
        self.waits
            .nanos
            .fetch_add(nanos, std::sync::atomic::Ordering::Relaxed);
        polled
    }
}
