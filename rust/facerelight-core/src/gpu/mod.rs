//! Adapter and device choice, and waiting on the GPU without hanging.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::error::GpuError;

/// Environment variable that forces the adapter choice: `auto`, `hardware`
/// or `software`.
pub const ADAPTER_ENV: &str = "FACERELIGHT_ADAPTER";

/// How long any single wait on the GPU may take before it becomes an error.
pub const GPU_TIMEOUT: Duration = Duration::from_secs(30);

/// Which adapter to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AdapterChoice {
    /// A hardware adapter when there is one, a software one otherwise.
    #[default]
    Auto,
    /// Only a discrete or integrated GPU.
    Hardware,
    /// Only a CPU adapter (Mesa lavapipe).
    Software,
}

impl AdapterChoice {
    pub fn parse(s: &str) -> Option<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "" | "auto" => Some(Self::Auto),
            "hardware" | "gpu" => Some(Self::Hardware),
            "software" | "cpu" | "lavapipe" => Some(Self::Software),
            _ => None,
        }
    }

    /// The choice from [`ADAPTER_ENV`], `Auto` when unset.
    pub fn from_env() -> Result<Self, GpuError> {
        match std::env::var(ADAPTER_ENV) {
            Ok(v) => Self::parse(&v).ok_or_else(|| {
                GpuError::NoAdapter(format!(
                    "{ADAPTER_ENV}={v:?} is not one of auto, hardware, software"
                ))
            }),
            Err(_) => Ok(Self::Auto),
        }
    }
}

/// What was picked, for logs and benchmark reports.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AdapterSummary {
    pub name: String,
    pub backend: String,
    pub device_type: String,
    pub driver: String,
}

/// One device and queue, shared by every renderer of a process.
pub struct GpuContext {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub adapter: wgpu::Adapter,
    pub summary: AdapterSummary,
    lost: Arc<Mutex<Option<String>>>,
    uncaptured: Arc<Mutex<Option<String>>>,
}

fn is_software(info: &wgpu::AdapterInfo) -> bool {
    info.device_type == wgpu::DeviceType::Cpu
}

fn is_hardware(info: &wgpu::AdapterInfo) -> bool {
    matches!(
        info.device_type,
        wgpu::DeviceType::DiscreteGpu
            | wgpu::DeviceType::IntegratedGpu
            | wgpu::DeviceType::VirtualGpu
    )
}

/// Features the renderer uses when present; none is required.
fn optional_features() -> wgpu::Features {
    wgpu::Features::FLOAT32_FILTERABLE | wgpu::Features::TIMESTAMP_QUERY
}

impl GpuContext {
    /// Opens a device on Vulkan following `choice`.
    pub fn new(choice: AdapterChoice) -> Result<Self, GpuError> {
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        // GL would open a second, idle software context on machines without
        // a GPU; everything here runs on Vulkan.
        desc.backends = wgpu::Backends::VULKAN;
        let instance = wgpu::Instance::new(desc);
        let adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::VULKAN));
        if adapters.is_empty() {
            return Err(GpuError::NoAdapter("no Vulkan adapter was found".into()));
        }
        let names: Vec<String> = adapters
            .iter()
            .map(|a| {
                let i = a.get_info();
                format!("{} ({:?})", i.name, i.device_type)
            })
            .collect();
        let rank = |a: &wgpu::Adapter| -> Option<u8> {
            let info = a.get_info();
            match choice {
                AdapterChoice::Software => is_software(&info).then_some(0),
                AdapterChoice::Hardware => match info.device_type {
                    wgpu::DeviceType::DiscreteGpu => Some(0),
                    wgpu::DeviceType::IntegratedGpu => Some(1),
                    _ if is_hardware(&info) => Some(2),
                    _ => None,
                },
                AdapterChoice::Auto => Some(match info.device_type {
                    wgpu::DeviceType::DiscreteGpu => 0,
                    wgpu::DeviceType::IntegratedGpu => 1,
                    wgpu::DeviceType::VirtualGpu => 2,
                    wgpu::DeviceType::Cpu => 3,
                    wgpu::DeviceType::Other => 4,
                }),
            }
        };
        let adapter = adapters
            .into_iter()
            .filter_map(|a| rank(&a).map(|r| (r, a)))
            .min_by_key(|(r, _)| *r)
            .map(|(_, a)| a)
            .ok_or_else(|| {
                GpuError::NoAdapter(format!(
                    "none of the Vulkan adapters found is {}: {}",
                    match choice {
                        AdapterChoice::Software => "a software (CPU) adapter",
                        AdapterChoice::Hardware => "a hardware GPU",
                        AdapterChoice::Auto => "usable",
                    },
                    names.join(", ")
                ))
            })?;
        let info = adapter.get_info();
        let features = adapter.features() & optional_features();
        let mut limits = wgpu::Limits::default().using_resolution(adapter.limits());
        // Deferred lighting hands the lights to the fragment stage as flat
        // inputs: as many as the adapter has.
        limits.max_inter_stage_shader_variables = limits
            .max_inter_stage_shader_variables
            .max(adapter.limits().max_inter_stage_shader_variables);
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("facerelight"),
            required_features: features,
            required_limits: limits,
            ..Default::default()
        }))
        .map_err(|e| GpuError::RequestDevice {
            adapter: info.name.clone(),
            reason: e.to_string(),
        })?;
        let lost = Arc::new(Mutex::new(None));
        let lost_in_cb = Arc::clone(&lost);
        // Errors no scope captured would panic by default; keep the first
        // one and report it from the next call instead.
        let uncaptured = Arc::new(Mutex::new(None));
        let uncaptured_in_cb = Arc::clone(&uncaptured);
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut slot) = uncaptured_in_cb.lock() {
                slot.get_or_insert_with(|| one_line(&e));
            }
        }));
        device.set_device_lost_callback(move |reason, message| {
            if let Ok(mut slot) = lost_in_cb.lock() {
                *slot = Some(format!("{reason:?}: {message}"));
            }
        });
        let summary = AdapterSummary {
            name: info.name.clone(),
            backend: format!("{:?}", info.backend),
            device_type: format!("{:?}", info.device_type),
            driver: format!("{} {}", info.driver, info.driver_info)
                .trim()
                .to_string(),
        };
        Ok(GpuContext {
            device,
            queue,
            adapter,
            summary,
            lost,
            uncaptured,
        })
    }

    /// Opens a device following [`ADAPTER_ENV`].
    pub fn from_env() -> Result<Self, GpuError> {
        Self::new(AdapterChoice::from_env()?)
    }

    pub fn has_feature(&self, f: wgpu::Features) -> bool {
        self.device.features().contains(f)
    }

    /// An error if the device has been lost or an uncaptured validation
    /// error happened since the last check.
    pub fn check_lost(&self) -> Result<(), GpuError> {
        if let Some(message) = self.uncaptured.lock().ok().and_then(|mut s| s.take()) {
            return Err(GpuError::Validation {
                what: "GPU command",
                message,
            });
        }
        match self.lost.lock() {
            Ok(slot) => match slot.as_ref() {
                Some(why) => Err(GpuError::DeviceLost(why.clone())),
                None => Ok(()),
            },
            Err(_) => Err(GpuError::DeviceLost("device-lost flag poisoned".into())),
        }
    }

    /// Waits for all submitted work, at most [`GPU_TIMEOUT`].
    pub fn wait(&self, what: &'static str) -> Result<(), GpuError> {
        self.wait_for(what, None)
    }

    /// Waits for `submission` (every submission when None) and runs the
    /// callbacks of what has finished, with the same deadline as
    /// [`GpuContext::wait`].
    pub fn wait_for(
        &self,
        what: &'static str,
        submission: Option<wgpu::SubmissionIndex>,
    ) -> Result<(), GpuError> {
        self.check_lost()?;
        self.device
            .poll(wgpu::PollType::Wait {
                submission_index: submission,
                timeout: Some(GPU_TIMEOUT),
            })
            .map_err(|e| match e {
                wgpu::PollError::Timeout => GpuError::Timeout {
                    what,
                    seconds: GPU_TIMEOUT.as_secs_f64(),
                },
                other => GpuError::DeviceLost(other.to_string()),
            })?;
        self.check_lost()
    }

    /// Runs `f` inside validation and out-of-memory error scopes and turns
    /// a captured error into [`GpuError::Validation`] (one line). Scopes
    /// are per thread: errors of other threads' calls are not caught here.
    pub fn scoped<T>(&self, what: &'static str, f: impl FnOnce() -> T) -> Result<T, GpuError> {
        let memory = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let validation = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let out = f();
        let invalid = pollster::block_on(validation.pop());
        let out_of_memory = pollster::block_on(memory.pop());
        match invalid.or(out_of_memory) {
            Some(err) => Err(GpuError::Validation {
                what,
                message: one_line(&err),
            }),
            None => Ok(out),
        }
    }
}

/// A wgpu error on one line: wgpu's text spreads the error and its causes
/// over several indented lines under headings ("Validation Error",
/// "Caused by:"); the causes are kept, joined with ": ".
pub fn one_line(err: &wgpu::Error) -> String {
    let text = err.to_string();
    let parts: Vec<&str> = text
        .lines()
        .map(str::trim)
        .filter(|l| {
            !matches!(
                *l,
                "" | "Caused by:" | "Validation Error" | "Internal Error"
            )
        })
        .collect();
    if parts.is_empty() {
        text.trim().to_string()
    } else {
        parts.join(": ")
    }
}

#[cfg(test)]
mod tests {
    use super::one_line;

    #[test]
    fn wgpu_errors_are_reported_on_one_line() {
        let e = wgpu::Error::Validation {
            source: Box::new(std::fmt::Error),
            description: "Validation Error\n\nCaused by:\n  In Device::create_buffer, label = \
                          'Staging::buffer'\n    Buffer size 269907456 is greater than the \
                          maximum buffer size (268435456)\n"
                .into(),
        };
        assert_eq!(
            one_line(&e),
            "In Device::create_buffer, label = 'Staging::buffer': Buffer size 269907456 is \
             greater than the maximum buffer size (268435456)"
        );
    }
}
