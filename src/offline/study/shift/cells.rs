//! The cells of `study shift`: a rigid reference, each effect of a real arm alone (its joints'
//! compliance, the pick-and-place payload, the warm-up), and all of them together on stiffer
//! and softer joints, on a factory-calibrated arm, with the errors commissioning already
//! handles, and with registrations that creep through the shift.

use crate::study::mismatch::{ANISOTROPIC, Condition, ISOTROPIC, misregistration};
use jointwatch_detect::calib::ur_calibration::UrCalibration;
use jointwatch_kin::FrameSpec;
use jointwatch_kin::RobotModel;
use jointwatch_kin::gravity::Payload;
use jointwatch_rig::emulator::mechanics::{MechanicsSpec, Warmup};
use jointwatch_rig::emulator::{ArmSpec, CellSpec, RegistrationCreep};

/// The factory calibration of the "factory" cells' arm (made-up deltas of a real arm's size).
const FACTORY_CALIBRATION: &str = include_str!("ur10_factory_calibration.conf");

/// One cell of the shift study.
pub type ShiftCell = Condition;

/// Stiffnesses (Nm/rad) of the stiffer arm: the stiff ends of a cobot's range.
pub(crate) const STIFFER: [f64; 6] = [5e5, 5e5, 5e5, 1e5, 1e5, 1e5];
/// Of the softer arm.
pub(crate) const SOFTER: [f64; 6] = [2.5e5, 2.5e5, 2.5e5, 5e4, 5e4, 5e4];

fn pick_and_place() -> Vec<Payload> {
    vec![
        Payload::NONE,
        Payload {
            mass_kg: 5.0,
            cog_mm: [0.0, 0.0, 60.0],
        },
    ]
}

fn warmup() -> Warmup {
    Warmup {
        rise_k: 12.0,
        ..Warmup::default()
    }
}

fn factory_arm() -> RobotModel {
    UrCalibration::parse(FACTORY_CALIBRATION, "ur10_factory_calibration.conf")
        .expect("the embedded calibration parses")
        .apply(&RobotModel::ur10(), "a factory calibration")
}

fn mechanics(stiffness: Option<[f64; 6]>, payload: bool, warm: bool) -> MechanicsSpec {
    MechanicsSpec {
        stiffness_nm_per_rad: stiffness.unwrap_or([0.0; 6]),
        payload_cycle: if payload {
            pick_and_place()
        } else {
            Vec::new()
        },
        warmup: if warm { warmup() } else { Warmup::default() },
        report_signals: true,
        ..MechanicsSpec::default()
    }
}

/// The study's cells, the rigid reference first.
// Long (81 lines): a table of the nine shift cells written as data
pub fn cells() -> Vec<ShiftCell> {
    let (iso, aniso) = (ISOTROPIC, ANISOTROPIC);
    let cell = |m: MechanicsSpec| CellSpec {
        mechanics: m,
        ..CellSpec::default()
    };
    let all = |k| mechanics(Some(k), true, true);
    let (camera, tool) = misregistration();
    vec![
        ShiftCell {
            name: "rigid",
            description: "a rigid, cold arm that carries nothing (the latency reference)",
            optical: iso,
            cell: cell(mechanics(None, false, false)),
        },
        ShiftCell {
            name: "compliance",
            description: "the stiffer joints (5e5 Nm/rad on joints 1-3, 1e5 on 4-6) bending under the arm's own weight only",
            optical: iso,
            cell: cell(mechanics(Some(STIFFER), false, false)),
        },
        ShiftCell {
            name: "payload",
            description: "the stiffer joints and the pick-and-place: 0 and 5 kg (centre 60 mm out along the flange's axis) every other move",
            optical: iso,
            cell: cell(mechanics(Some(STIFFER), true, false)),
        },
        ShiftCell {
            name: "warm-up",
            description: "a rigid arm warming by 12 K from cold (time constant 20 min, links growing 23e-6 per K)",
            optical: iso,
            cell: cell(mechanics(None, false, true)),
        },
        ShiftCell {
            name: "stiffer",
            description: "the stiffer joints, the pick-and-place and the warm-up together",
            optical: iso,
            cell: cell(all(STIFFER)),
        },
        ShiftCell {
            name: "softer",
            description: "the softer joints (2.5e5 Nm/rad on joints 1-3, 5e4 on 4-6), the pick-and-place and the warm-up",
            optical: iso,
            cell: cell(all(SOFTER)),
        },
        ShiftCell {
            name: "stiffer-factory",
            description: "the stiffer cell on an arm with a factory calibration of a real arm's size (up to 4.3 mm and 0.24 deg off the nominal table)",
            optical: iso,
            cell: CellSpec {
                arm: ArmSpec::Table(Box::new(factory_arm())),
                ..cell(all(STIFFER))
            },
        },
        ShiftCell {
            name: "softer-combined",
            description: "the softer cell with the errors commissioning already handles: 0.3 mm / 0.03 deg of DH error, the camera misregistered by 0.3 deg and 2 mm, the tool by 1 mm, anisotropic noise (0.6 mm along the line of sight) and the pose 4 ms behind the joints",
            optical: aniso,
            cell: CellSpec {
                arm: ArmSpec::DhError {
                    mm: 0.3,
                    deg: 0.03,
                    seed: 33,
                },
                camera_error: camera,
                tool_error: tool,
                stream_delay_ms: 4.0,
                ..cell(all(SOFTER))
            },
        },
        ShiftCell {
            name: "softer-creep",
            description: "the softer cell whose registrations creep through the shift (time constant 2 h): the camera's by 0.3 mm and 0.016 deg, the marker body's by 0.1 mm and 0.019 deg, neither about its own z axis",
            optical: iso,
            cell: CellSpec {
                creep: creep(),
                ..cell(all(SOFTER))
            },
        },
    ]
}

/// The registrations' creep of the "creep" cell: no published figures; a camera mount
/// settling and a marker plate working loose by a few tenths of a millimetre. Neither turns
/// about its own z axis: the camera's turn about the base's vertical is a change of joint 1's
/// zero, the body's about the flange axis one of joint 6's, to every measurement, and is
/// raised as such (the cell is to be registered again).
fn creep() -> RegistrationCreep {
    RegistrationCreep {
        camera: FrameSpec {
            xyz_mm: [0.2, -0.15, 0.15],
            rotvec_deg: [0.012, -0.01, 0.0],
        },
        tool: FrameSpec {
            xyz_mm: [0.06, 0.05, -0.06],
            rotvec_deg: [-0.015, 0.012, 0.0],
        },
        time_constant_s: 7200.0,
    }
}
