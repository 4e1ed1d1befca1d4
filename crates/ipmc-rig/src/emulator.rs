//! A virtual rig on a pseudo-terminal: the drive of [`crate::device`] speaking the protocol,
//! the strip's plant at 1 kHz, the drive circuit's current, the laser, and the camera rendered
//! by [`ipmc_vision::synth`] at the configured rate into a Y4M stream, all in real time.
//!
//! Faults are injected at set times ([`Injection`]); the emulator notes when each began and
//! when the strip's voltage reached 0 V after it ([`FaultRecord`]), which is the evidence the
//! hardware-in-the-loop tests check.

use crate::board::{Board, BoardModel, PartFaults};
use crate::camera::Y4mWriter;
use crate::device::{AdcReads, Device, DeviceLimits};
use crate::options::options;
use crate::protocol::{CalValues, DEVICE_IDLE_RESCAN_MS, Decoder, MAX_FRAME, Message, ResetCause};
use crate::{Error, Result};
use ipmc_plant::geometry::StripGeometry;
use ipmc_plant::sensors::{DriveCircuit, GaussianNoise, LaserSensor};
use ipmc_plant::{DiscreteSystem, IpmcModel, rng::Xoshiro256PlusPlus};
use ipmc_vision::source::GrayImage;
use ipmc_vision::synth::{Renderer, Scene};
use serialport::{SerialPort, TTYPort};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

/// A fault the emulator injects.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub enum InjectedFault {
    /// The strip is disconnected: no current, no drive.
    Unplug,
    /// The strip's terminals are shorted: the current is the voltage over 1 Ω.
    Short,
    /// The strip is jammed: its tip (camera and laser) stays where it is.
    Stuck,
    /// The camera stops sending frames (the stream stays open).
    CameraStall,
    /// `bytes` random bytes are written onto the link.
    Garbage {
        /// How many.
        bytes: usize,
    },
    /// Every later frame is sent `delay_ms` late.
    LateFrames {
        /// The delay (ms).
        delay_ms: f64,
    },
    /// The DAC ignores every later word (a broken SPI line, a dead chip).
    DacStuck,
    /// The DAC's output shuts down (the board's divider holds it near mid-scale).
    DacShutdown,
    /// The ADC stops answering: every read is invalid.
    AdcDead,
    /// The firmware's main loop hangs: no tick, no telemetry; the hardware watchdog resets
    /// the MCU.
    Hang,
    /// The supply browns out for 50 ms: the MCU is held in reset, then boots.
    BrownOut,
    /// The reset pin is pulsed: the MCU boots at once.
    Reset,
}

impl InjectedFault {
    /// A short name: `unplug`, `short`, `stuck`, `camera-stall`, `garbage`, `late-frames`,
    /// `dac-stuck`, `dac-shutdown`, `adc-dead`, `hang`, `brown-out`, `reset`.
    pub fn name(&self) -> &'static str {
        match self {
            InjectedFault::Unplug => "unplug",
            InjectedFault::Short => "short",
            InjectedFault::Stuck => "stuck",
            InjectedFault::CameraStall => "camera-stall",
            InjectedFault::Garbage { .. } => "garbage",
            InjectedFault::LateFrames { .. } => "late-frames",
            InjectedFault::DacStuck => "dac-stuck",
            InjectedFault::DacShutdown => "dac-shutdown",
            InjectedFault::AdcDead => "adc-dead",
            InjectedFault::Hang => "hang",
            InjectedFault::BrownOut => "brown-out",
            InjectedFault::Reset => "reset",
        }
    }
}

impl std::str::FromStr for Injection {
    type Err = Error;

    /// `KIND@SECONDS`, e.g. `unplug@6`, `garbage:200@5`, `late-frames:30@4`.
    fn from_str(s: &str) -> Result<Self> {
        let bad = |why: &str| Error::Spec {
            spec: s.to_owned(),
            why: format!(
                "{why}; expected KIND@SECONDS with KIND one of unplug, short, stuck, camera-stall, garbage:BYTES, late-frames:MS, dac-stuck, dac-shutdown, adc-dead, hang, brown-out, reset"
            ),
        };
        let (kind, at) = s.split_once('@').ok_or_else(|| bad("no '@'"))?;
        let at_s: f64 = at.parse().map_err(|_| bad("a bad time"))?;
        if !(at_s.is_finite() && at_s >= 0.0) {
            return Err(bad("a negative or non-finite time"));
        }
        let (name, arg) = match kind.split_once(':') {
            Some((n, a)) => (n, Some(a)),
            None => (kind, None),
        };
        let num = |a: Option<&str>| -> Result<f64> {
            let v: f64 = a
                .ok_or_else(|| bad("a missing value"))?
                .parse()
                .map_err(|_| bad("a bad value"))?;
            if v.is_finite() && v >= 0.0 {
                Ok(v)
            } else {
                Err(bad("a negative value"))
            }
        };
        let fault = match name {
            "unplug" => InjectedFault::Unplug,
            "short" => InjectedFault::Short,
            "stuck" => InjectedFault::Stuck,
            "camera-stall" => InjectedFault::CameraStall,
            "dac-stuck" => InjectedFault::DacStuck,
            "dac-shutdown" => InjectedFault::DacShutdown,
            "adc-dead" => InjectedFault::AdcDead,
            "hang" => InjectedFault::Hang,
            "brown-out" => InjectedFault::BrownOut,
            "reset" => InjectedFault::Reset,
            "garbage" => {
                let n = num(arg)?;
                if n > 1e6 {
                    return Err(bad("more than 10^6 bytes"));
                }
                InjectedFault::Garbage { bytes: n as usize }
            }
            "late-frames" => InjectedFault::LateFrames {
                delay_ms: num(arg)?.min(10_000.0),
            },
            _ => return Err(bad("an unknown kind")),
        };
        Ok(Injection { at_s, fault })
    }
}

/// A fault and when it begins (s after the emulator starts).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Injection {
    /// Onset (s from the emulator's start).
    pub at_s: f64,
    /// What.
    pub fault: InjectedFault,
}

/// What became of an injected fault. Serialized flat, as `ipmc run --json` and `ipmc rig
/// emulate --json` print it: `fault` (its [`InjectedFault::name`]), `at_s`, `zero_at_s`,
/// `reset_at_s`, `zero_after_ms` and `reset_after_ms`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultRecord {
    /// The fault.
    pub injection: Injection,
    /// When the drive first put no voltage on the strip at or after the onset: the stage off
    /// or 0 V applied (s from the start); `None` if it never did.
    pub zero_at_s: Option<f64>,
    /// When the MCU reset because of it (s from the start), for the faults that reset it.
    pub reset_at_s: Option<f64>,
}

impl FaultRecord {
    /// Milliseconds from the onset to 0 V.
    pub fn zero_after_ms(&self) -> Option<f64> {
        self.zero_at_s.map(|z| (z - self.injection.at_s) * 1e3)
    }

    /// Milliseconds from the onset to the MCU's reset.
    pub fn reset_after_ms(&self) -> Option<f64> {
        self.reset_at_s.map(|z| (z - self.injection.at_s) * 1e3)
    }
}

#[cfg(feature = "serde")]
impl serde::Serialize for FaultRecord {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let mut st = s.serialize_struct("FaultRecord", 6)?;
        st.serialize_field("fault", self.injection.fault.name())?;
        st.serialize_field("at_s", &self.injection.at_s)?;
        st.serialize_field("zero_at_s", &self.zero_at_s)?;
        st.serialize_field("reset_at_s", &self.reset_at_s)?;
        st.serialize_field("zero_after_ms", &self.zero_after_ms())?;
        st.serialize_field("reset_after_ms", &self.reset_after_ms())?;
        st.end()
    }
}

options! {
    /// The virtual rig's settings: [`EmulatorOptions::default`] (or
    /// [`EmulatorOptions::builder`]), the setters, [`EmulatorOptionsBuilder::build`].
    #[derive(Debug, Clone)]
    pub struct EmulatorOptions;
    /// [`EmulatorOptions`] being set up; [`EmulatorOptionsBuilder::build`] checks them.
    pub struct EmulatorOptionsBuilder;
    {
        /// The strip (default: the paper's relaxing strip, `IpmcModel::default()`).
        ref strip: IpmcModel,
        /// The drive circuit the current follows.
        copy circuit: DriveCircuit,
        /// The camera's view (default: `Scene::default()`, 640×480).
        ref scene: Scene,
        /// Camera frames per second (default 60). In (0, 1000].
        copy fps: f64,
        /// Whether to render the camera at all (default true); off when the host does not
        /// watch it (laser feedback, or frames from elsewhere), so that it costs no CPU.
        copy camera: bool,
        /// The laser (default: 20 mm from the clamp).
        copy laser: LaserSensor,
        /// The laser's analog range, mapped to 0..=4095 ADC counts.
        copy laser_scale: LaserScale,
        /// The drive's compiled-in settings.
        copy limits: DeviceLimits,
        /// The board's true analog values.
        copy board: BoardModel,
        /// What the drive's EEPROM holds at power-up (default: the calibration that describes
        /// `board`; `None`: blank, an uncalibrated board).
        copy eeprom: Option<CalValues>,
        /// Current-sense noise, σ (mA). Default 0.5 (half a count). Finite, ≥ 0.
        copy current_noise_ma: f64,
        /// Noise seed.
        copy seed: u64,
        /// The faults to inject.
        ref faults: Vec<Injection>,
        /// Where to put a symbolic link to the pseudo-terminal (`None`: none).
        ref link: Option<PathBuf>,
    }
}

impl Default for EmulatorOptions {
    fn default() -> Self {
        Self {
            strip: IpmcModel::default(),
            circuit: DriveCircuit::default(),
            scene: Scene::default(),
            fps: 60.0,
            camera: true,
            laser: LaserSensor::default(),
            laser_scale: LaserScale::default(),
            limits: DeviceLimits::default(),
            board: BoardModel::default(),
            eeprom: Some(BoardModel::default().true_calibration(-10_000, 20_000)),
            current_noise_ma: 0.5,
            seed: 1,
            faults: Vec::new(),
            link: None,
        }
    }
}

impl EmulatorOptions {
    /// The defaults, to change with the setters.
    pub fn builder() -> EmulatorOptionsBuilder {
        EmulatorOptionsBuilder(Self::default())
    }
}

impl EmulatorOptionsBuilder {
    /// The settings, checked.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming a frame rate outside (0, 1000] or a noise that is
    /// negative or not finite.
    pub fn build(self) -> Result<EmulatorOptions> {
        let o = self.0;
        ipmc_plant::InvalidParameter::check("fps", o.fps, "a value in (0, 1000]", |f| {
            f > 0.0 && f <= 1000.0
        })?;
        ipmc_plant::InvalidParameter::check(
            "current_noise_ma",
            o.current_noise_ma,
            "a finite value ≥ 0",
            |s| s >= 0.0,
        )?;
        Ok(o)
    }
}

/// A laser's analog range as ADC counts: `min_mm` reads 0, `max_mm` reads `full_scale`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaserScale {
    /// The reading at 0 counts (mm).
    pub min_mm: f64,
    /// The reading at full scale (mm).
    pub max_mm: f64,
    /// Counts at `max_mm`.
    pub full_scale: u16,
}

impl Default for LaserScale {
    /// −10…+10 mm over the board's 12-bit ADC.
    fn default() -> Self {
        Self {
            min_mm: -10.0,
            max_mm: 10.0,
            full_scale: 4095,
        }
    }
}

impl LaserScale {
    /// The counts for a reading (clamped to the range).
    pub fn counts(&self, mm: f64) -> u16 {
        let x = (mm - self.min_mm) / (self.max_mm - self.min_mm);
        (x.clamp(0.0, 1.0) * f64::from(self.full_scale)).round() as u16
    }

    /// The reading for `counts` (mm).
    pub fn mm(&self, counts: u16) -> f64 {
        self.min_mm + (self.max_mm - self.min_mm) * f64::from(counts) / f64::from(self.full_scale)
    }
}

/// Whether the drive's MCU runs.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Mcu {
    /// Ticking and reading the link.
    Running,
    /// The main loop hung at this time (µs): nothing ticks; the hardware watchdog fires.
    Hung(u64),
    /// Held in reset until this time (µs), then boots with this cause.
    InReset(u64, ResetCause),
}

/// State shared by the emulator's threads.
struct Shared {
    device: Device,
    /// The drive's clock at its last tick (µs): ideal, k ms at the k-th tick, whatever the
    /// host's scheduling did to the tick's wall-clock time, as a firmware's own clock is.
    tick_us: u64,
    mcu: Mcu,
    outbox: Vec<Message>,
    garbage: usize,
    /// When the host's last frame arrived.
    last_rx: Option<Instant>,
}

/// A running virtual rig. Dropping it stops its threads.
pub struct Emulator {
    shared: Arc<Mutex<Shared>>,
    camera_error: Arc<Mutex<Option<String>>>,
    link_path: String,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    records: Arc<Mutex<Vec<FaultRecord>>>,
    symlink: Option<PathBuf>,
    _slave: TTYPort,
}

impl Emulator {
    /// Starts the rig: the drive on a new pseudo-terminal, the physics at 1 kHz, and the camera
    /// writing Y4M into `video`.
    ///
    /// # Errors
    /// A scene the renderer refuses; [`Error::Link`] when no pseudo-terminal can be made.
    pub fn start(config: EmulatorOptions, video: impl Write + Send + 'static) -> Result<Self> {
        Self::start_with(config, move || Ok(video))
    }

    /// [`Emulator::start`] with the camera's stream opened by `open_video` on the camera's
    /// thread, so that opening a FIFO (which waits for its reader) holds up nothing else.
    ///
    /// # Errors
    /// As [`Emulator::start`].
    pub fn start_with<W, F>(config: EmulatorOptions, open_video: F) -> Result<Self>
    where
        W: Write + 'static,
        F: FnOnce() -> std::io::Result<W> + Send + 'static,
    {
        let renderer = Renderer::new(config.scene.clone())?;
        let plant_ts_s = 1.0 / f64::from(config.limits.telemetry_hz());
        let plant = config.strip.discretize(plant_ts_s)?.simulator();
        // The circuit's values are checked where they are discretised.
        ipmc_plant::sensors::DriveCurrent::new(config.circuit, plant_ts_s)?;
        let (master, slave) = TTYPort::pair().map_err(|e| Error::Link {
            what: format!("cannot make a pseudo-terminal: {e}"),
        })?;
        let link_path = slave.name().ok_or_else(|| Error::Link {
            what: "the pseudo-terminal has no name".into(),
        })?;
        if let Some(link) = &config.link {
            let _ = std::fs::remove_file(link);
            std::os::unix::fs::symlink(&link_path, link).map_err(|source| Error::Io {
                what: format!("symbolic link {}", link.display()),
                source,
            })?;
        }
        let mut reader = master.try_clone_native().map_err(|e| Error::Link {
            what: format!("{link_path}: {e}"),
        })?;
        reader
            .set_timeout(Duration::from_millis(DEVICE_IDLE_RESCAN_MS))
            .map_err(|e| Error::Link {
                what: format!("{link_path}: {e}"),
            })?;
        let shared = Arc::new(Mutex::new(Shared {
            device: Device::new(config.limits, config.eeprom),
            tick_us: 0,
            mcu: Mcu::Running,
            outbox: Vec::new(),
            garbage: 0,
            last_rx: None,
        }));
        let stop = Arc::new(AtomicBool::new(false));
        let tip_bits = Arc::new(AtomicU64::new(0f64.to_bits()));
        let t0 = Instant::now();
        let records = Arc::new(Mutex::new(
            config
                .faults
                .iter()
                .map(|&injection| FaultRecord {
                    injection,
                    zero_at_s: None,
                    reset_at_s: None,
                })
                .collect::<Vec<_>>(),
        ));
        let spawn = |name: &str, f: Box<dyn FnOnce() + Send>| {
            thread::Builder::new()
                .name(name.into())
                .spawn(f)
                .map_err(|e| Error::Link {
                    what: format!("cannot start the emulator's {name} thread: {e}"),
                })
        };
        let mut threads = Vec::new();
        {
            let (shared, stop) = (shared.clone(), stop.clone());
            threads.push(spawn(
                "emulator-link",
                Box::new(move || link_thread(reader, shared, stop)),
            )?);
        }
        {
            let physics = Physics {
                board: Board::new(config.board, config.circuit),
                config: config.clone(),
                plant: Box::new(plant),
                ts_s: plant_ts_s,
                noise: GaussianNoise::new(config.current_noise_ma, config.seed)?,
                rng: Xoshiro256PlusPlus::new(config.seed),
                tip_mm: 0.0,
            };
            let (shared, stop, tip, records) = (
                shared.clone(),
                stop.clone(),
                tip_bits.clone(),
                records.clone(),
            );
            threads.push(spawn(
                "emulator-physics",
                Box::new(move || physics.run(master, shared, stop, tip, records, t0)),
            )?);
        }
        let camera_error = Arc::new(Mutex::new(None));
        if config.camera {
            let failed = camera_error.clone();
            let (stop, tip) = (stop.clone(), tip_bits.clone());
            let (fps, faults) = (config.fps, config.faults.clone());
            threads.push(spawn(
                "emulator-camera",
                Box::new(move || match open_video() {
                    Ok(video) => camera_thread(renderer, video, fps, faults, stop, tip, t0),
                    Err(e) => {
                        if let Ok(mut f) = failed.lock() {
                            *f = Some(format!("cannot open the video stream: {e}"));
                        }
                    }
                }),
            )?);
        }
        Ok(Self {
            shared,
            camera_error,
            link_path,
            stop,
            threads,
            records,
            symlink: config.link.clone(),
            _slave: slave,
        })
    }

    /// [`Emulator::start`] with the camera writing into an in-process pipe, whose reading end
    /// is returned (for [`crate::camera::LiveCamera::from_reader`]).
    ///
    /// # Errors
    /// As [`Emulator::start`]; [`Error::Io`] when no pipe can be made.
    pub fn spawn(config: EmulatorOptions) -> Result<(Self, std::io::PipeReader)> {
        let (r, w) = std::io::pipe().map_err(|source| Error::Io {
            what: "a pipe for the emulator's camera".into(),
            source,
        })?;
        Ok((Self::start(config, w)?, r))
    }

    /// The pseudo-terminal the drive answers on (e.g. `/dev/pts/3`).
    pub fn link_path(&self) -> &str {
        &self.link_path
    }

    /// What became of the injected faults so far.
    pub fn records(&self) -> Vec<FaultRecord> {
        self.records.lock().map(|r| r.clone()).unwrap_or_default()
    }

    /// Why the camera stopped before the emulator did, if it could not open its stream.
    pub fn camera_error(&self) -> Option<String> {
        self.camera_error.lock().ok()?.clone()
    }

    /// How long since the host last sent anything, `None` before it first did.
    pub fn host_silent_for(&self) -> Option<Duration> {
        self.shared.lock().ok()?.last_rx.map(|t| t.elapsed())
    }

    /// Whether [`Emulator::stop`] was called or a thread ended.
    pub fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed) || self.threads.iter().any(|t| t.is_finished())
    }

    /// Stops the threads and waits for them.
    pub fn stop(mut self) -> Vec<FaultRecord> {
        self.halt();
        self.records()
    }

    fn halt(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
        if let Some(link) = self.symlink.take() {
            let _ = std::fs::remove_file(link);
        }
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        self.halt();
    }
}

fn sleep_until(deadline: Instant) {
    let now = Instant::now();
    if deadline > now {
        thread::sleep(deadline - now);
    }
}

/// Reads the host's frames into the device (nothing while its MCU is hung or in reset: the
/// bytes are lost as in a receive ring nobody empties).
fn link_thread(mut reader: TTYPort, shared: Arc<Mutex<Shared>>, stop: Arc<AtomicBool>) {
    let mut decoder = Decoder::new();
    let mut buf = [0u8; 256];
    let mut bad = 0;
    while !stop.load(Ordering::Relaxed) {
        let n = match reader.read(&mut buf) {
            Ok(n) => n,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                        | std::io::ErrorKind::WouldBlock
                ) =>
            {
                // The line has been idle for the drive's rescan time: a false header must
                // not hold a real frame back any longer.
                0
            }
            // EIO while no host has the terminal open: wait for one.
            Err(_) => {
                thread::sleep(Duration::from_millis(5));
                continue;
            }
        };
        let Ok(mut s) = shared.lock() else { return };
        if s.mcu != Mcu::Running {
            decoder = Decoder::new();
            bad = 0;
            continue;
        }
        // A frame received between two ticks is handled before the next one, as the
        // firmware's main loop does: on the drive's clock it came at the last tick.
        let now = s.tick_us;
        let Shared { device, outbox, .. } = &mut *s;
        if n == 0 {
            if decoder.pending() == 0 {
                continue;
            }
            for frame in decoder.idle() {
                device.on_frame(frame, now, outbox);
            }
        } else {
            s.last_rx = Some(Instant::now());
            let Shared { device, outbox, .. } = &mut *s;
            for frame in decoder.feed(&buf[..n]) {
                device.on_frame(frame, now, outbox);
            }
        }
        let rejected = decoder.stats().bad_frames;
        while bad < rejected {
            s.device.bad_frame();
            bad += 1;
        }
    }
}

struct Physics {
    config: EmulatorOptions,
    board: Board,
    plant: Box<dyn DiscreteSystem + Send>,
    ts_s: f64,
    noise: GaussianNoise,
    rng: Xoshiro256PlusPlus,
    tip_mm: f64,
}

impl Physics {
    fn active(&self, t_s: f64, pred: impl Fn(&InjectedFault) -> bool) -> Option<Injection> {
        self.config
            .faults
            .iter()
            .find(|i| i.at_s <= t_s && pred(&i.fault))
            .copied()
    }

    fn part_faults(&self, t_s: f64) -> PartFaults {
        let on = |f: InjectedFault| self.active(t_s, |g| *g == f).is_some();
        PartFaults {
            dac_stuck: on(InjectedFault::DacStuck),
            dac_shutdown: on(InjectedFault::DacShutdown),
            adc_dead: on(InjectedFault::AdcDead),
            unplugged: on(InjectedFault::Unplug),
            shorted: on(InjectedFault::Short),
        }
    }

    /// The MCU-level faults, once each at their onset (`fired` marks them), then the MCU's
    /// hardware watchdog and the end of a reset; garbage goes into `out`. Returns `t_s` if
    /// the MCU booted this tick.
    fn mcu_faults(
        &mut self,
        s: &mut Shared,
        fired: &mut [bool],
        t_s: f64,
        now: u64,
        out: &mut Vec<u8>,
    ) -> Option<f64> {
        for (i, inj) in self.config.faults.iter().enumerate() {
            if inj.at_s > t_s || fired[i] {
                continue;
            }
            fired[i] = true;
            match inj.fault {
                InjectedFault::Hang => s.mcu = Mcu::Hung(now),
                InjectedFault::BrownOut => {
                    s.mcu = Mcu::InReset(now + 50_000, ResetCause::BROWN_OUT)
                }
                InjectedFault::Reset => s.mcu = Mcu::InReset(now, ResetCause::EXTERNAL),
                InjectedFault::Garbage { bytes } => {
                    s.garbage += bytes;
                    for _ in 0..bytes {
                        out.push(self.rng.next_u64() as u8);
                    }
                }
                _ => {}
            }
        }
        let hw_watchdog_us = u64::from(self.config.limits.hw_watchdog_ms()) * 1000;
        match s.mcu {
            Mcu::Hung(since) if now >= since + hw_watchdog_us => {
                s.mcu = Mcu::InReset(now, ResetCause::WATCHDOG)
            }
            _ => {}
        }
        if let Mcu::InReset(until, cause) = s.mcu
            && now >= until
        {
            s.device.reset(cause);
            s.outbox.clear();
            s.mcu = Mcu::Running;
            return Some(t_s);
        }
        None
    }

    /// The ADC's reads of this moment: the laser on the tip, the board's channels with the
    /// current's noise.
    fn reads(
        &mut self,
        geometry: &StripGeometry,
        parts: PartFaults,
        counts_per_ma: f64,
    ) -> AdcReads {
        let tip_mm = self.tip_mm;
        let laser_mm = self
            .config
            .laser
            .read_mm(geometry, tip_mm)
            .unwrap_or(f64::NAN);
        let laser_adc = if laser_mm.is_finite() {
            self.config.laser_scale.counts(laser_mm)
        } else {
            0
        };
        let noise = self.noise.sample() * counts_per_ma;
        self.board.reads(parts, laser_adc, noise)
    }

    fn run(
        mut self,
        mut master: TTYPort,
        shared: Arc<Mutex<Shared>>,
        stop: Arc<AtomicBool>,
        tip: Arc<AtomicU64>,
        records: Arc<Mutex<Vec<FaultRecord>>>,
        t0: Instant,
    ) {
        let geometry = self.config.scene.geometry();
        let period = Duration::from_secs_f64(self.ts_s);
        let mut frame = [0u8; MAX_FRAME];
        let mut out = Vec::with_capacity(4 * MAX_FRAME);
        let mut stuck_tip: Option<f64> = None;
        let mut fired = vec![false; self.config.faults.len()];
        let counts_per_ma = self.config.board.current_counts_per_ma();
        let mut k: u64 = 0;
        while !stop.load(Ordering::Relaxed) {
            k += 1;
            sleep_until(t0 + period * k as u32);
            let t_s = t0.elapsed().as_secs_f64();
            let now = k * 1000;
            let parts = self.part_faults(t_s);
            let Ok(mut s) = shared.lock() else { return };
            out.clear();
            let reset_now = self.mcu_faults(&mut s, &mut fired, t_s, now, &mut out);
            // The laser and the ADC's reads of this moment, then the drive's tick.
            let reads = self.reads(&geometry, parts, counts_per_ma);
            s.tick_us = now;
            let (code, enable, telemetry) = if s.mcu == Mcu::Running {
                let o = s.device.tick(now, reads);
                (Some(o.dac_code), o.arm, Some(o.telemetry))
            } else {
                (None, false, None)
            };
            for m in s.outbox.drain(..) {
                let n = m.encode(&mut frame);
                out.extend_from_slice(&frame[..n]);
            }
            if let Some(t) = telemetry {
                let n = Message::Telemetry(t).encode(&mut frame);
                out.extend_from_slice(&frame[..n]);
            }
            drop(s);

            // The board over the next millisecond, and the strip on its terminals.
            self.board.step(code, enable, parts);
            let strip_v = self.board.strip_v();
            let mut tip_mm = self.plant.step(strip_v);
            if self.active(t_s, |f| *f == InjectedFault::Stuck).is_some() {
                tip_mm = *stuck_tip.get_or_insert(tip_mm);
            }
            tip.store(tip_mm.to_bits(), Ordering::Relaxed);
            self.tip_mm = tip_mm;

            let safe = !self.board.stage_on() || telemetry.is_some_and(|t| t.applied_mv == 0);
            record(&records, t_s, safe, reset_now);
            // A host that is not reading fills the terminal's buffer; drop telemetry then
            // rather than block the physics.
            let _ = master.write_all(&out);
        }
    }
}

/// The fault records at `t_s`: when the output was first `safe` (the stage off or 0 V applied)
/// after each onset, and the MCU's reset `reset_now` for the faults that reset it.
fn record(records: &Mutex<Vec<FaultRecord>>, t_s: f64, safe: bool, reset_now: Option<f64>) {
    let Ok(mut r) = records.lock() else { return };
    for rec in r.iter_mut().filter(|r| r.injection.at_s <= t_s) {
        if safe && rec.zero_at_s.is_none() {
            rec.zero_at_s = Some(t_s);
        }
        if let Some(at) = reset_now
            && rec.reset_at_s.is_none()
            && matches!(
                rec.injection.fault,
                InjectedFault::Hang | InjectedFault::BrownOut | InjectedFault::Reset
            )
        {
            rec.reset_at_s = Some(at);
        }
    }
}

/// Renders a frame every 1/fps s with the tip where the physics put it.
fn camera_thread(
    mut renderer: Renderer,
    video: impl Write,
    fps: f64,
    faults: Vec<Injection>,
    stop: Arc<AtomicBool>,
    tip: Arc<AtomicU64>,
    t0: Instant,
) {
    let scene = renderer.scene().clone();
    let Ok(mut writer) = Y4mWriter::new(video, scene.width_px(), scene.height_px(), fps) else {
        return;
    };
    let mut image = GrayImage::new(scene.width_px(), scene.height_px());
    let period = Duration::from_secs_f64(1.0 / fps);
    let mut k: u32 = 0;
    while !stop.load(Ordering::Relaxed) {
        // A camera that could not write (no reader yet) skips the frames it missed rather
        // than sending them in a burst.
        let behind = (t0.elapsed().as_secs_f64() / period.as_secs_f64()).floor() as u32;
        if behind > k + 1 {
            k = behind;
        }
        let due = t0 + period * k;
        sleep_until(due);
        let t_s = due.duration_since(t0).as_secs_f64();
        let stalled = faults
            .iter()
            .any(|i| i.at_s <= t_s && i.fault == InjectedFault::CameraStall);
        let late_ms = faults
            .iter()
            .filter(|i| i.at_s <= t_s)
            .filter_map(|i| match i.fault {
                InjectedFault::LateFrames { delay_ms } => Some(delay_ms),
                _ => None,
            })
            .fold(0.0, f64::max);
        let tip_mm = f64::from_bits(tip.load(Ordering::Relaxed));
        if !stalled {
            if renderer
                .render_into(k as usize, tip_mm, &mut image)
                .is_err()
            {
                return;
            }
            if late_ms > 0.0 {
                thread::sleep(Duration::from_secs_f64(late_ms * 1e-3));
            }
            if writer.write(&image).is_err() {
                // The reader went away.
                return;
            }
        }
        k += 1;
    }
}

/// The pseudo-terminal's path as a `Path`.
impl AsRef<Path> for Emulator {
    fn as_ref(&self) -> &Path {
        Path::new(&self.link_path)
    }
}
