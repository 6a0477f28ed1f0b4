//! The renderer's target: colour and depth, and the ring of staging
//! buffers that frames are copied into and read back from.

use std::collections::VecDeque;

use crate::error::Error;
use crate::gpu::GpuContext;

use super::Renderer;

use super::options::TargetFormat;
use super::passes::{texture_2d, DEPTH_FORMAT};
use super::readback::Staging;

/// A read-back image: `height` rows of `width` pixels of `channels` f32.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub channels: u32,
    pub data: Vec<f32>,
}

/// A frame as the target stores it (see [`super::Renderer::read_back_native`]).
#[derive(Debug, Clone, PartialEq)]
pub struct NativeImage {
    pub width: u32,
    pub height: u32,
    pub format: TargetFormat,
    pub bytes: Vec<u8>,
}

/// How many frames [`super::FrameOptions::read_back`] may queue before one is read.
pub const MAX_QUEUED_READBACKS: usize = 4;

/// Which queued frame a readback takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Take {
    /// The oldest: frames come back in the order they were drawn.
    Oldest,
    /// The newest: a frame read at once while older ones stay queued.
    Newest,
}

pub(crate) struct Target {
    pub format: TargetFormat,
    pub width: u32,
    pub height: u32,
    pub color: wgpu::Texture,
    pub color_view: wgpu::TextureView,
    pub depth_view: wgpu::TextureView,
    /// Staging buffers, made as the readback queue first needs them.
    stagings: Vec<Staging>,
    /// Frames copied for readback and not read yet, oldest first: the
    /// staging buffer and the submission that fills it.
    queued: VecDeque<(usize, wgpu::SubmissionIndex)>,
}

impl Target {
    pub fn new(ctx: &GpuContext, width: u32, height: u32, format: TargetFormat) -> Self {
        let color = texture_2d(
            &ctx.device,
            "Renderer::color",
            width,
            height,
            format.wgpu(),
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
        );
        let depth = texture_2d(
            &ctx.device,
            "Renderer::depth",
            width,
            height,
            DEPTH_FORMAT,
            // Read by deferred lighting while bound read-only for its depth test.
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
        );
        Target {
            format,
            width,
            height,
            color_view: color.create_view(&Default::default()),
            depth_view: depth.create_view(&Default::default()),
            stagings: Vec::new(),
            queued: VecDeque::new(),
            color,
        }
    }

    /// Frames queued for readback and not read yet.
    pub fn queued(&self) -> usize {
        self.queued.len()
    }

    /// Forgets the queued frames.
    pub fn drop_queued(&mut self) {
        self.queued.clear();
    }

    /// A staging buffer no queued frame holds, made if there is none.
    fn free_staging(&mut self, device: &wgpu::Device) -> usize {
        let free = (0..self.stagings.len()).find(|i| self.queued.iter().all(|(q, _)| q != i));
        free.unwrap_or_else(|| {
            self.stagings.push(Staging::new(
                device,
                self.width,
                self.height,
                self.format.bytes_per_pixel(),
            ));
            self.stagings.len() - 1
        })
    }

    /// Records the copy of the frame into a free staging buffer; returns
    /// the buffer, to [`Target::queue`] once the copy is submitted.
    pub fn record_copy(
        &mut self,
        device: &wgpu::Device,
        encoder: &mut wgpu::CommandEncoder,
    ) -> usize {
        let i = self.free_staging(device);
        self.stagings[i].record_copy(encoder, &self.color);
        i
    }

    /// Queues the frame copied into `staging` by `submission`.
    pub fn queue(&mut self, staging: usize, submission: wgpu::SubmissionIndex) {
        self.queued.push_back((staging, submission));
    }

    /// The staging buffer a read takes, and the submission to wait for:
    /// the oldest (or newest) queued frame, or else the last frame, copied
    /// now.
    fn next_readback(&mut self, ctx: &GpuContext, take: Take) -> (usize, wgpu::SubmissionIndex) {
        let queued = match take {
            Take::Oldest => self.queued.pop_front(),
            Take::Newest => self.queued.pop_back(),
        };
        if let Some(queued) = queued {
            return queued;
        }
        let mut encoder = ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("Renderer::read_back"),
            });
        let i = self.record_copy(&ctx.device, &mut encoder);
        (i, ctx.queue.submit([encoder.finish()]))
    }

    /// The frame `take` says, in the target's own format.
    pub fn read_native(&mut self, ctx: &GpuContext, take: Take) -> Result<NativeImage, Error> {
        let (i, index) = self.next_readback(ctx, take);
        Ok(NativeImage {
            width: self.width,
            height: self.height,
            format: self.format,
            bytes: self.stagings[i].read(ctx, index)?,
        })
    }

    /// The frame `take` says, as RGBA f32.
    pub fn read_float(&mut self, ctx: &GpuContext, take: Take) -> Result<Image, Error> {
        let (i, index) = self.next_readback(ctx, take);
        let staging = &self.stagings[i];
        let mut data: Vec<f32> = Vec::with_capacity((staging.width * staging.height * 4) as usize);
        match self.format {
            TargetFormat::Rgba8 => staging.read_rows(ctx, index, |row| {
                data.extend(row.iter().map(|&b| f32::from(b) / 255.0));
            })?,
            TargetFormat::Rgba16Float => staging.read_rows(ctx, index, |row| {
                data.extend(
                    row.chunks_exact(2)
                        .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32()),
                );
            })?,
        }
        Ok(Image {
            width: self.width,
            height: self.height,
            channels: 4,
            data,
        })
    }
}

impl Renderer {
    /// Waits for the frames submitted so far.
    pub fn finish(&self) -> Result<(), Error> {
        self.ctx.wait("frame")?;
        Ok(())
    }

    /// Waits for the frames submitted before the last one, leaving the
    /// last in flight: the pacing of a pipeline one frame deep, where the
    /// CPU records frame n + 1 while frame n draws.
    pub fn finish_previous(&self) -> Result<(), Error> {
        if let Some(index) = &self.submissions[0] {
            self.ctx.wait_for("frame", Some(index.clone()))?;
        }
        Ok(())
    }

    /// Frames queued by [`FrameOptions::read_back`] and not read back yet.
    pub fn queued_readbacks(&self) -> usize {
        self.target.queued()
    }

    /// Forgets the queued frames without reading them.
    pub fn drop_queued_readbacks(&mut self) {
        self.target.drop_queued();
    }

    /// Copies a frame back in the target's own format, rows top to
    /// bottom, unconverted: 4 bytes a pixel on RGBA8, 4 little-endian f16
    /// on RGBA16F. The cheapest readback (no conversion, a quarter or half
    /// of the float32 image's bytes). Which frame: see [`Renderer::read_back`].
    pub fn read_back_native(&mut self) -> Result<NativeImage, Error> {
        self.read_back_native_taking(Take::Oldest)
    }

    /// Copies a frame back: RGBA f32, rows top to bottom. The frame is the
    /// oldest one queued by [`FrameOptions::read_back`], or the last frame
    /// drawn when none is queued. Waits for that frame only: later frames
    /// may still be drawing.
    pub fn read_back(&mut self) -> Result<Image, Error> {
        self.read_back_taking(Take::Oldest)
    }

    /// [`Renderer::read_back_native`] of the queued frame `take` says.
    pub fn read_back_native_taking(&mut self, take: Take) -> Result<NativeImage, Error> {
        self.target.read_native(&self.ctx, take)
    }

    /// [`Renderer::read_back`] of the queued frame `take` says.
    pub fn read_back_taking(&mut self, take: Take) -> Result<Image, Error> {
        self.target.read_float(&self.ctx, take)
    }
}
