//! A WT61CL on a real serial port: 115200 baud, 8 data bits, no parity, one stop bit, no flow
//! control, opened through the `serialport` crate (built without libudev). What arrives is read
//! into a fixed buffer and through the frame decoder of [`super::wt61cl`]; each frame is handed
//! on with the CLOCK_MONOTONIC time at which the read that completed it returned. Nothing is
//! allocated per read; noise and bad frames are counted by the decoder, read failures here.

use std::io::Read;
use std::time::Duration;

use jointwatch_ipc::time::monotonic_ns;
use serialport::{DataBits, FlowControl, Parity, StopBits, TTYPort};

use super::wt61cl::{Decoder, Wt61Frame};

/// The sensor's factory line speed.
pub(crate) const BAUD: u32 = 115_200;

/// How long one read waits for bytes before it reports none.
pub(crate) const READ_TIMEOUT: Duration = Duration::from_millis(20);

/// Why the port cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum Wt61PortError {
    /// The device cannot be opened or set to 115200 8N1.
    #[error("WT61CL on {device}: cannot open it at 115200 8N1: {source}")]
    Open {
        /// The device path.
        device: String,
        /// The serial library's reason.
        source: serialport::Error,
    },
    /// Reading failed (the device went away, for instance).
    #[error("WT61CL on {device}: read failed: {source}")]
    Read {
        /// The device path.
        device: String,
        /// The system's reason.
        source: std::io::Error,
    },
}

/// What came through the port so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PortCounts {
    /// Bytes read.
    pub bytes: u64,
    /// Frames decoded (every kind).
    pub frames: u64,
    /// Frames dropped for a bad checksum or type.
    pub bad_frames: u64,
    /// Bytes skipped while looking for a frame header.
    pub skipped_bytes: u64,
}

/// An open sensor port.
pub struct Wt61Port {
    device: String,
    port: TTYPort,
    decoder: Decoder,
    buf: [u8; 256],
    bytes: u64,
    frames: u64,
}

impl Wt61Port {
    /// Opens `device` (e.g. `/dev/ttyUSB0`) at 115200 8N1.
    pub fn open(device: &str) -> Result<Self, Wt61PortError> {
        let port = serialport::new(device, BAUD)
            .data_bits(DataBits::Eight)
            .parity(Parity::None)
            .stop_bits(StopBits::One)
            .flow_control(FlowControl::None)
            .timeout(READ_TIMEOUT)
            .open_native()
            .map_err(|source| Wt61PortError::Open {
                device: device.into(),
                source,
            })?;
        Ok(Wt61Port {
            device: device.into(),
            port,
            decoder: Decoder::default(),
            buf: [0; 256],
            bytes: 0,
            frames: 0,
        })
    }

    /// The port's descriptor, for `poll(2)` (a read after it says readable does not wait).
    pub(crate) fn raw_fd(&self) -> std::os::fd::RawFd {
        std::os::fd::AsRawFd::as_raw_fd(&self.port)
    }

    /// The device path.
    pub fn device(&self) -> &str {
        &self.device
    }

    /// One read (waiting up to `READ_TIMEOUT` for bytes): every frame it completes goes to
    /// `on_frame` with the time the read returned. Returns the bytes read (0 when none came).
    pub fn poll(
        &mut self,
        mut on_frame: impl FnMut(Wt61Frame, u64),
    ) -> Result<usize, Wt61PortError> {
        let n = match self.port.read(&mut self.buf) {
            Ok(n) => n,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                0
            }
            Err(source) => {
                return Err(Wt61PortError::Read {
                    device: self.device.clone(),
                    source,
                });
            }
        };
        let t = monotonic_ns();
        self.bytes += n as u64;
        let frames = &mut self.frames;
        self.decoder.feed(&self.buf[..n], |f| {
            *frames += 1;
            on_frame(f, t);
        });
        Ok(n)
    }

    /// The counts so far.
    pub fn counts(&self) -> PortCounts {
        PortCounts {
            bytes: self.bytes,
            frames: self.frames,
            bad_frames: self.decoder.bad_frames,
            skipped_bytes: self.decoder.skipped_bytes,
        }
    }
}
