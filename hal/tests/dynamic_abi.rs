//! The host's side of the plugin ABI against a plugin built into this test
//! through the same C ABI (exohal_plugin's export side): every device kind
//! crosses the boundary and back, errors keep their kind and message,
//! panics become errors and leave the device in error, `None` reads stay
//! `None`, and every device made is destroyed exactly once.

use exohal_core::{
    CalibrationStatus, Camera, Classification, Classifier, DeviceError, ErrorKind, Frame, Imu,
    ImuSample, Leg, Motor, MotorCommand, MotorFault, MotorState, PixelFormat, Terrain,
};
use exohal_hal::plugin::dynamic::{DynamicPlugin, from_static_descriptor};
use exohal_hal::{BodyMotion, BuildContext, DeviceKind, Plugin as _, RunClock, SharedResources};
use exohal_plugin::{Context, Exported, Kind, ParamDecl, Params, Plugin};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

static ALIVE: AtomicUsize = AtomicUsize::new(0);

/// Held by each test: they count the same live devices.
fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|p| p.into_inner())
}

/// Counts live devices, to check that the host destroys each one.
struct Alive;
impl Alive {
    fn new() -> Self {
        ALIVE.fetch_add(1, Ordering::SeqCst);
        Alive
    }
}
impl Drop for Alive {
    fn drop(&mut self) {
        ALIVE.fetch_sub(1, Ordering::SeqCst);
    }
}

struct Everything;

struct Cam {
    n: u64,
    _alive: Alive,
}
impl Camera for Cam {
    fn start(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }
    fn read(&mut self) -> Result<Option<Frame>, DeviceError> {
        self.n += 1;
        match self.n {
            1 => Ok(None),
            2 => Ok(Some(Frame {
                t_ns: 7,
                width: 2,
                height: 1,
                format: PixelFormat::Rgb8,
                data: vec![1, 2, 3, 4, 5, 6],
                truth: Some(Terrain::DeclineStairs),
                truth_changes: None,
            })),
            3 => Err(DeviceError::new(ErrorKind::Timeout, "no frame in 100 ms")),
            _ => panic!("camera exploded"),
        }
    }
    fn stop(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }
}

struct Echo {
    scale: f64,
    _alive: Alive,
}
impl Classifier for Echo {
    fn start(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }
    fn classify(&mut self, frame: &Frame) -> Result<Classification, DeviceError> {
        if frame.data.first() == Some(&0) {
            panic!("a frame starting with 0");
        }
        let terrain = frame.truth.unwrap_or(Terrain::LevelGround);
        let mut probabilities = [0.0; 3];
        probabilities[terrain.index()] = (self.scale * frame.data.len() as f64) as f32;
        Ok(Classification {
            t_ns: frame.t_ns,
            terrain,
            confidence: probabilities[terrain.index()],
            probabilities,
        })
    }
}

struct BodyImu {
    ctx: Context,
    _alive: Alive,
}
impl Imu for BodyImu {
    fn start(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }
    fn read(&mut self) -> Result<Option<ImuSample>, DeviceError> {
        let leg = self.ctx.leg.unwrap_or(Leg::Left);
        let Some((angle, velocity)) = self.ctx.body_hip(leg) else {
            return Err(DeviceError::new(ErrorKind::Disconnected, "no body"));
        };
        Ok(Some(ImuSample {
            t_ns: self.ctx.now_ns(),
            hip_flexion_rad: angle,
            hip_velocity_rad_s: velocity,
            calibration: CalibrationStatus {
                system: 1,
                gyro: 2,
                accel: 3,
                mag: 0,
            },
        }))
    }
    fn stop(&mut self) -> Result<(), DeviceError> {
        Err(DeviceError::new(
            ErrorKind::DeviceFault,
            "stuck in CONFIG mode",
        ))
    }
}

struct Drive {
    last: Option<MotorCommand>,
    _alive: Alive,
}
impl Motor for Drive {
    fn start(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }
    fn write(&mut self, command: MotorCommand) -> Result<(), DeviceError> {
        self.last = Some(command);
        Ok(())
    }
    fn read(&mut self) -> Result<Option<MotorState>, DeviceError> {
        Ok(self.last.map(|c| MotorState {
            t_ns: 1,
            position_rad: 0.25,
            velocity_rad_s: match c {
                MotorCommand::Release => 0.0,
                MotorCommand::Velocity { velocity_rad_s } => velocity_rad_s,
            },
            current_a: -1.5,
            temperature_c: 41.0,
            fault: MotorFault::OverCurrent,
        }))
    }
    fn stop(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }
}

impl Plugin for Everything {
    const NAME: &'static str = "everything";
    const VERSION: &'static str = "0.0.1";
    const SUMMARY: &'static str = "one of each kind";
    const KINDS: &'static [Kind] = &[Kind::Camera, Kind::Classifier, Kind::Imu, Kind::Motor];

    fn parameters() -> Vec<ParamDecl> {
        vec![
            ParamDecl::float("scale", 0.1, "confidence per byte")
                .range(0.0, 1.0)
                .for_kind(Kind::Classifier),
            ParamDecl::bool("refuse", false, "fail to make the motor").for_kind(Kind::Motor),
        ]
    }

    fn camera(_p: &Params, _ctx: &Context) -> Result<Box<dyn Camera + Send>, DeviceError> {
        Ok(Box::new(Cam {
            n: 0,
            _alive: Alive::new(),
        }))
    }
    fn classifier(p: &Params, _ctx: &Context) -> Result<Box<dyn Classifier + Send>, DeviceError> {
        Ok(Box::new(Echo {
            scale: p.float("scale")?,
            _alive: Alive::new(),
        }))
    }
    fn imu(_p: &Params, ctx: &Context) -> Result<Box<dyn Imu + Send>, DeviceError> {
        Ok(Box::new(BodyImu {
            ctx: ctx.clone(),
            _alive: Alive::new(),
        }))
    }
    fn motor(p: &Params, ctx: &Context) -> Result<Box<dyn Motor + Send>, DeviceError> {
        if p.bool("refuse")? {
            return Err(ctx.config_error("refused, as asked"));
        }
        Ok(Box::new(Drive {
            last: None,
            _alive: Alive::new(),
        }))
    }
}

fn plugin() -> DynamicPlugin {
    static EXPORTED: std::sync::OnceLock<Exported> = std::sync::OnceLock::new();
    let e = EXPORTED.get_or_init(Exported::new::<Everything>);
    // SAFETY: the descriptor lives in a static.
    unsafe { from_static_descriptor(e.descriptor()) }.unwrap()
}

struct Body;
impl BodyMotion for Body {
    fn hip(&self, leg: Leg) -> (f64, f64) {
        (0.1 + leg.index() as f64, -2.0)
    }
    fn t_ns(&self) -> Option<u64> {
        Some(123_456)
    }
}

fn ctx(section: &str, leg: Option<Leg>, body: bool) -> BuildContext {
    BuildContext {
        section: section.into(),
        leg,
        seed: 9,
        world: None,
        pixels_needed: true,
        clock: RunClock::new(),
        body: body.then(|| Arc::new(Body) as Arc<dyn BodyMotion>),
        shared: SharedResources::default(),
        faults: Vec::new(),
    }
}

fn table(text: &str) -> toml::Table {
    text.parse().unwrap()
}

#[test]
fn every_kind_crosses_the_boundary_and_back() {
    let _one = one_at_a_time();
    let p = plugin();
    assert_eq!(p.info().name, "everything");
    assert_eq!(p.info().kinds, DeviceKind::ALL);
    assert_eq!(
        p.parameters(DeviceKind::Classifier),
        table("scale = 0.1"),
        "defaults of the kind only"
    );

    let mut camera = p.camera(&table(""), &ctx("camera", None, false)).unwrap();
    camera.start().unwrap();
    assert_eq!(camera.read().unwrap(), None);
    let frame = camera.read().unwrap().unwrap();
    assert_eq!(
        (
            frame.t_ns,
            frame.width,
            frame.height,
            &frame.data[..],
            frame.truth
        ),
        (
            7,
            2,
            1,
            &[1u8, 2, 3, 4, 5, 6][..],
            Some(Terrain::DeclineStairs)
        )
    );
    let e = camera.read().unwrap_err();
    assert_eq!(e.kind, ErrorKind::Timeout, "{e}");
    assert!(
        e.message
            .contains("[camera] plugin everything: no frame in 100 ms"),
        "{e}"
    );
    let e = camera.read().unwrap_err();
    assert!(
        e.message.contains("the plugin panicked: camera exploded"),
        "{e}"
    );
    let e = camera.read().unwrap_err();
    assert!(
        e.message.contains("panicked earlier"),
        "a panicked device stays in error: {e}"
    );

    let mut classifier = p
        .classifier(&table("scale = 0.125"), &ctx("classifier", None, false))
        .unwrap();
    classifier.start().unwrap();
    let c = classifier.classify(&frame).unwrap();
    assert_eq!(c.terrain, Terrain::DeclineStairs);
    assert_eq!(c.confidence, 0.75, "scale 0.125 times 6 bytes");
    assert_eq!(c.t_ns, 7);
    let zero = Frame {
        data: vec![0],
        ..frame.clone()
    };
    let e = classifier.classify(&zero).unwrap_err();
    assert!(e.message.contains("a frame starting with 0"), "{e}");
    assert!(
        classifier.classify(&frame).is_err(),
        "poisoned after the panic"
    );

    let mut imu = p
        .imu(&table(""), &ctx("imu.right", Some(Leg::Right), true))
        .unwrap();
    imu.start().unwrap();
    let s = imu.read().unwrap().unwrap();
    assert_eq!(
        (s.t_ns, s.hip_flexion_rad, s.hip_velocity_rad_s),
        (123_456, 1.1, -2.0)
    );
    assert_eq!((s.calibration.system, s.calibration.accel), (1, 3));
    let e = imu.stop().unwrap_err();
    assert_eq!(e.kind, ErrorKind::DeviceFault, "{e}");
    let mut bodiless = p
        .imu(&table(""), &ctx("imu.left", Some(Leg::Left), false))
        .unwrap();
    assert_eq!(bodiless.read().unwrap_err().kind, ErrorKind::Disconnected);

    let mut motor = p
        .motor(&table(""), &ctx("motor.left", Some(Leg::Left), false))
        .unwrap();
    motor.start().unwrap();
    assert_eq!(motor.read().unwrap(), None);
    motor
        .write(MotorCommand::Velocity {
            velocity_rad_s: 1.5,
        })
        .unwrap();
    let state = motor.read().unwrap().unwrap();
    assert_eq!((state.velocity_rad_s, state.current_a), (1.5, -1.5));
    assert_eq!(state.fault, MotorFault::OverCurrent);
    motor.write(MotorCommand::Release).unwrap();
    assert_eq!(motor.read().unwrap().unwrap().velocity_rad_s, 0.0);
    motor.stop().unwrap();

    let e = p
        .motor(
            &table("refuse = true"),
            &ctx("motor.right", Some(Leg::Right), false),
        )
        .err()
        .unwrap();
    assert_eq!(e.kind, ErrorKind::Config);
    assert!(
        e.message.contains("[motor.right]: refused, as asked"),
        "{e}"
    );
    let e = p
        .classifier(&table("scale = 3.0"), &ctx("classifier", None, false))
        .err()
        .unwrap();
    assert!(
        e.message
            .contains("[classifier] scale: expected a number in [0, 1], found 3"),
        "{e}"
    );

    assert_eq!(ALIVE.load(Ordering::SeqCst), 5);
    drop((camera, classifier, imu, bodiless, motor));
    assert_eq!(
        ALIVE.load(Ordering::SeqCst),
        0,
        "each device destroyed once"
    );
}

#[test]
fn a_device_outlives_its_plugin() {
    let _one = one_at_a_time();
    let p = plugin();
    let mut classifier = p
        .classifier(&table(""), &ctx("classifier", None, false))
        .unwrap();
    drop(p);
    let frame = Frame {
        t_ns: 1,
        width: 0,
        height: 0,
        format: PixelFormat::Jpeg,
        data: vec![9; 4],
        truth: None,
        truth_changes: None,
    };
    assert_eq!(
        classifier.classify(&frame).unwrap().terrain,
        Terrain::LevelGround
    );
}
