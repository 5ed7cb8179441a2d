//! The virtual servo-hydraulic rigs modelled on the thesis' four case studies (ch. 8): their
//! layouts, parameters and transducers. Every value is a plausible laboratory figure, documented
//! where it is set; drives are actuator displacement commands in mm.

use super::hydraulic::{Actuator, Crank, Element, HydraulicRig, Node, Response, Term};
use super::RigError;

/// An actuator of `force_kn` rated force at 21 MPa supply, with a valve of `lpm` l/min at full
/// opening (no load), `hz` valve bandwidth, a moving mass `kg`, a ±`stroke_mm` stroke and a
/// proportional gain `kp` (valve current per metre of error) and ΔP stabilisation, as
/// servo-hydraulic displacement loops are usually tuned (the flow integrates: no integral action
/// is needed for zero steady-state error without load; under load the ΔP term leaves a small
/// load-dependent error, linear and part of what is identified).
fn actuator(
    name: &str,
    force_kn: f64,
    lpm: f64,
    hz: f64,
    kg: f64,
    stroke_mm: f64,
    kp: f64,
) -> Actuator {
    let supply = 21e6;
    let area = force_kn * 1e3 / supply;
    Actuator {
        name: name.into(),
        area,
        supply,
        flow: lpm / 60e3,
        bulk: 1.2e9,
        // both chambers over the full stroke, plus 0.2 l of manifold and hose
        volume: area * 2.0 * stroke_mm * 1e-3 + 0.2e-3,
        mass: kg,
        friction: 600.0,
        leak: 2e-12,
        valve_hz: hz,
        valve_zeta: 0.7,
        kp,
        ki: 0.0,
        kd: 0.0,
        // about a tenth of the current for the full supply pressure across the piston
        kdp: 0.1 / supply,
        stroke: stroke_mm * 1e-3,
        crank: None,
    }
}

/// A rubber element: stiffness k, doubling at a deflection of `double_mm`, damping c growing by
/// `growth` per mm of deflection.
fn rubber(
    name: &str,
    from: Node,
    to: Node,
    k: f64,
    double_mm: f64,
    c: f64,
    growth: f64,
) -> Element {
    let d = double_mm * 1e-3;
    Element {
        name: name.into(),
        from,
        to,
        k,
        stiffening: 1.0 / (d * d),
        c,
        damping_growth: growth * 1e3,
    }
}

/// A linear spring–damper (a torsion bar, a load cell, a beam, a strong-floor mounting).
fn spring(name: &str, from: Node, to: Node, k: f64, c: f64) -> Element {
    Element {
        name: name.into(),
        from,
        to,
        k,
        stiffening: 0.0,
        c,
        damping_growth: 0.0,
    }
}

fn response(name: &str, unit: &str, terms: Vec<(Term, f64)>) -> Response {
    Response {
        name: name.into(),
        unit: unit.into(),
        terms,
        offset: 0.0,
    }
}

fn masses(m: &[(&str, f64)]) -> Vec<(String, f64)> {
    m.iter().map(|(n, kg)| (n.to_string(), *kg)).collect()
}

/// The bell cranks of case studies 2 and 4: 1:2, input arm 120 mm, output arm 12° off
/// perpendicular at rest.
fn crank_1_2() -> Option<Crank> {
    Some(Crank {
        arm: 0.12,
        ratio: 2.0,
        angle: 12f64.to_radians(),
    })
}

/// Case study 1 (sec. 8.2): the high-speed spring tester at 256 Hz. One 15 kN actuator with a
/// 60 l/min, 150 Hz valve drives a guided shaft (2.5 kg) through a 1:6.2 crank (input arm 25 mm)
/// and a connecting rod (1.5 MN/m); the shaft compresses five valve springs (5 × 24 kN/m,
/// progressive towards coil contact: stiffness doubled at 8 mm) against the frame. Response:
/// the external LVDT on the spring displacement, mm. Impulsive displacements up to ±12 mm.
pub fn spring_tester() -> Result<HydraulicRig, RigError> {
    let mut act = actuator("actuator", 15.0, 60.0, 250.0, 6.0, 25.0, 250.0);
    // a short-stroke actuator with its valve manifold close-coupled: 0.05 l beside the chambers
    act.volume = act.area * 2.0 * 0.025 + 0.05e-3;
    act.crank = Some(Crank {
        arm: 0.025,
        ratio: 6.2,
        angle: 6f64.to_radians(),
    });
    HydraulicRig::new(
        "spring_tester",
        256.0,
        16,
        1e-3,
        vec![act],
        masses(&[("shaft", 0.8)]),
        vec![
            spring("rod", Node::Actuator(0), Node::Mass(0), 1.5e6, 150.0),
            rubber(
                "springs",
                Node::Mass(0),
                Node::Ground,
                1.2e5,
                8.0,
                40.0,
                0.2,
            ),
        ],
        vec![response(
            "spring_disp",
            "mm",
            vec![(Term::Displacement(Node::Mass(0)), 1e3)],
        )],
    )
}

/// Case study 2 (sec. 8.3): the minibus suspension rig at 64 Hz. Two 40 kN actuators turn the
/// wishbones (35 kg) through 1:2 bell cranks and rubber bushings (600 kN/m, doubling at 5 mm);
/// each wishbone twists its torsion bar (200 kN/m at the wheel) against the gearbox crossmember
/// (25 kg, 5 MN/m to the strong floor) and has its shock absorber (1.2 kNs/m); a 25 kN actuator
/// shakes the gearbox (120 kg) through a rubber isolator (300 kN/m, doubling at 6 mm) on two load
/// cells (2 MN/m each) on the crossmember. Responses: the two torsion-bar shear strains (µε;
/// 0.2 µε/N) and the summed gearbox load cells (kN) — the three loads of fig. 8.13.
pub fn suspension3() -> Result<HydraulicRig, RigError> {
    let mut left = actuator("wishbone_left", 40.0, 38.0, 80.0, 18.0, 75.0, 450.0);
    left.crank = crank_1_2();
    let mut right = left.clone();
    right.name = "wishbone_right".into();
    let gearbox = actuator("gearbox", 25.0, 38.0, 80.0, 12.0, 50.0, 450.0);
    let (wl, wr, gb, cm) = (Node::Mass(0), Node::Mass(1), Node::Mass(2), Node::Mass(3));
    HydraulicRig::new(
        "suspension3",
        64.0,
        32,
        1e-3,
        vec![left, right, gearbox],
        masses(&[
            ("wishbone_left", 35.0),
            ("wishbone_right", 35.0),
            ("gearbox", 120.0),
            ("crossmember", 25.0),
        ]),
        vec![
            rubber("bushing_left", Node::Actuator(0), wl, 6e5, 5.0, 800.0, 0.3),
            rubber("bushing_right", Node::Actuator(1), wr, 6e5, 5.0, 800.0, 0.3),
            spring("torsion_bar_left", wl, cm, 2e5, 150.0),
            spring("torsion_bar_right", wr, cm, 2e5, 150.0),
            spring("damper_left", wl, Node::Ground, 0.0, 1200.0),
            spring("damper_right", wr, Node::Ground, 0.0, 1200.0),
            rubber("isolator", Node::Actuator(2), gb, 3e5, 6.0, 900.0, 0.4),
            spring("loadcell_front", gb, cm, 2e6, 200.0),
            spring("loadcell_rear", gb, cm, 2e6, 200.0),
            spring("chassis", cm, Node::Ground, 5e6, 3000.0),
        ],
        vec![
            response("strain_left", "µε", vec![(Term::Force(2), 0.2)]),
            response("strain_right", "µε", vec![(Term::Force(3), 0.2)]),
            response(
                "gearbox_load",
                "kN",
                vec![(Term::Force(7), 1e-3), (Term::Force(8), 1e-3)],
            ),
        ],
    )
}

/// Case study 3 (sec. 8.4): the passenger-vehicle body rig at 64 Hz. Two 25 kN actuators move the
/// rear wheels (semi-trailing arms, 30 kg) through rubber wheel adaptors; each arm hangs from the
/// longitudinal beam on its coil spring and shock absorber and pivots in a progressive rubber
/// bushing on the body; two 10 kN actuators press the boot load onto the longitudinal beams
/// (40 kg) through rubber pads; the beams bend against the body shell (350 kg), which sits on the
/// test stand (30 MN/m), and are tied by the rear panel — so the strains see every actuator. Responses:
/// the two arm-to-body relative displacements (mm) and the two beam bending strains (µε).
pub fn vehicle4() -> Result<HydraulicRig, RigError> {
    let wheel = |n: &str| actuator(n, 25.0, 38.0, 80.0, 12.0, 75.0, 450.0);
    let boot = |n: &str| actuator(n, 10.0, 19.0, 100.0, 8.0, 50.0, 450.0);
    let (al, ar, bl, br, body) = (
        Node::Mass(0),
        Node::Mass(1),
        Node::Mass(2),
        Node::Mass(3),
        Node::Mass(4),
    );
    HydraulicRig::new(
        "vehicle4",
        64.0,
        32,
        1e-3,
        vec![
            wheel("wheel_left"),
            wheel("wheel_right"),
            boot("boot_left"),
            boot("boot_right"),
        ],
        masses(&[
            ("arm_left", 30.0),
            ("arm_right", 30.0),
            ("beam_left", 40.0),
            ("beam_right", 40.0),
            ("body", 350.0),
        ]),
        vec![
            rubber("adaptor_left", Node::Actuator(0), al, 8e5, 6.0, 600.0, 0.2),
            rubber("adaptor_right", Node::Actuator(1), ar, 8e5, 6.0, 600.0, 0.2),
            spring("coil_left", al, bl, 6e4, 1500.0),
            spring("coil_right", ar, br, 6e4, 1500.0),
            rubber("pivot_left", al, body, 3e5, 5.0, 400.0, 0.3),
            rubber("pivot_right", ar, body, 3e5, 5.0, 400.0, 0.3),
            rubber("pad_left", Node::Actuator(2), bl, 4e5, 4.0, 500.0, 0.3),
            rubber("pad_right", Node::Actuator(3), br, 4e5, 4.0, 500.0, 0.3),
            spring("beam_bending_left", bl, body, 1.5e6, 300.0),
            spring("beam_bending_right", br, body, 1.5e6, 300.0),
            spring("rear_panel", bl, br, 4e5, 200.0),
            spring("test_stand", body, Node::Ground, 3e7, 3e4),
        ],
        vec![
            response(
                "arm_disp_left",
                "mm",
                vec![
                    (Term::Displacement(al), 1e3),
                    (Term::Displacement(body), -1e3),
                ],
            ),
            response(
                "arm_disp_right",
                "mm",
                vec![
                    (Term::Displacement(ar), 1e3),
                    (Term::Displacement(body), -1e3),
                ],
            ),
            response("beam_strain_left", "µε", vec![(Term::Force(8), 0.05)]),
            response("beam_strain_right", "µε", vec![(Term::Force(9), 0.05)]),
        ],
    )
}

/// Case study 4 (sec. 8.5): the pick-up chassis rig at 64 Hz. Two 40 kN actuators move the front
/// wheel spindles (40 kg) through 1:2 bell cranks and bushings; the spindles twist the torsion
/// bars against the front frame rails (60 kg each, tied by a cross member); two 10 kN actuators
/// load the frame rails through the rubber cab mounts; a 15 kN actuator shakes the engine
/// (180 kg) on its progressive rubber mounts, whose brackets bolt to both rails; the rails bend
/// against the rear frame (90 kg) held by the test stand (30 MN/m). Responses: the two torsion-bar shear
/// strains, the two rail bending strains behind the wheels and the engine-bracket strain (µε).
pub fn chassis5() -> Result<HydraulicRig, RigError> {
    let mut wl = actuator("spindle_left", 40.0, 38.0, 80.0, 18.0, 75.0, 450.0);
    wl.crank = crank_1_2();
    let mut wr = wl.clone();
    wr.name = "spindle_right".into();
    let cab = |n: &str| actuator(n, 10.0, 19.0, 100.0, 8.0, 50.0, 450.0);
    let engine = actuator("engine", 15.0, 25.0, 100.0, 10.0, 50.0, 450.0);
    let (sl, sr, rl, rr, en, rear) = (
        Node::Mass(0),
        Node::Mass(1),
        Node::Mass(2),
        Node::Mass(3),
        Node::Mass(4),
        Node::Mass(5),
    );
    HydraulicRig::new(
        "chassis5",
        64.0,
        32,
        1e-3,
        vec![wl, wr, cab("cab_left"), cab("cab_right"), engine],
        masses(&[
            ("spindle_left", 40.0),
            ("spindle_right", 40.0),
            ("rail_left", 60.0),
            ("rail_right", 60.0),
            ("engine", 180.0),
            ("rear_frame", 90.0),
        ]),
        vec![
            rubber("bushing_left", Node::Actuator(0), sl, 6e5, 5.0, 800.0, 0.3),
            rubber("bushing_right", Node::Actuator(1), sr, 6e5, 5.0, 800.0, 0.3),
            spring("torsion_bar_left", sl, rl, 2e5, 150.0),
            spring("torsion_bar_right", sr, rr, 2e5, 150.0),
            spring("damper_left", sl, rl, 0.0, 1400.0),
            spring("damper_right", sr, rr, 0.0, 1400.0),
            rubber(
                "cab_mount_left",
                Node::Actuator(2),
                rl,
                3e5,
                8.0,
                500.0,
                0.15,
            ),
            rubber(
                "cab_mount_right",
                Node::Actuator(3),
                rr,
                3e5,
                8.0,
                500.0,
                0.15,
            ),
            rubber("engine_mount", Node::Actuator(4), en, 4e5, 8.0, 900.0, 0.2),
            spring("bracket_left", en, rl, 1.2e6, 300.0),
            spring("bracket_right", en, rr, 1.2e6, 300.0),
            spring("cross_member", rl, rr, 5e5, 300.0),
            spring("rail_bending_left", rl, rear, 2e6, 400.0),
            spring("rail_bending_right", rr, rear, 2e6, 400.0),
            spring("test_stand", rear, Node::Ground, 3e7, 2e4),
        ],
        vec![
            response("torsion_left", "µε", vec![(Term::Force(2), 0.2)]),
            response("torsion_right", "µε", vec![(Term::Force(3), 0.2)]),
            response("rail_left", "µε", vec![(Term::Force(12), 0.05)]),
            response("rail_right", "µε", vec![(Term::Force(13), 0.05)]),
            response("engine_bracket", "µε", vec![(Term::Force(9), 0.1)]),
        ],
    )
}

/// The preset called `name`, or an error listing them.
pub fn preset(name: &str) -> Result<HydraulicRig, RigError> {
    match name {
        "spring_tester" => spring_tester(),
        "suspension3" => suspension3(),
        "vehicle4" => vehicle4(),
        "chassis5" => chassis5(),
        _ => Err(RigError::new(format!(
            "no rig preset `{name}`; the presets are spring_tester, suspension3, vehicle4, chassis5"
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::excite::{random, RandomSpec};
    use crate::ident::{arx, tests::opts, Kind};
    use crate::invert::{direct, Method, Source};
    use crate::iterate::{iterate, IterateOptions};
    use crate::rig::Rig;
    use crate::signal::Signals;

    /// Random drives, flat from 0.3 Hz to `hi`, `rms` mm on every actuator.
    fn drives(rig: &HydraulicRig, dur: f64, hi: f64, rms: f64, seed: u64) -> Signals {
        random(&RandomSpec::flat(
            rig.inputs(),
            rig.fs(),
            dur,
            (0.3, hi),
            rms,
            seed,
            1.0,
        ))
        .unwrap()
    }

    /// Identifies a direct reversed inverse (sec. 5.7.2, as in every case study of ch. 8) of
    /// `orders` on 64 s of 1 mm RMS random drives to 0.4 fs, then iterates (five corrections at
    /// most) towards the response of the rig to other drives (to 0.3 fs, a road-like band): the
    /// η of every iteration.
    fn campaign(rig: &mut HydraulicRig, orders: Vec<usize>) -> Vec<Vec<f64>> {
        let fs = rig.fs();
        let u = drives(rig, 64.0, 0.4 * fs, 1.0, 83);
        let y = rig.play(&u).unwrap();
        let mut o = opts(Kind::ReversedInverse, 0);
        o.order = orders;
        let model = arx(&u, &y, &o).unwrap();
        let inv = direct(Source::Arx(&model.equations())).unwrap();
        assert_eq!(inv.method(), Method::Direct);
        let desired = rig.play(&drives(rig, 32.0, 0.3 * fs, 1.0, 84)).unwrap();
        let o = IterateOptions {
            max_iter: 5,
            target: 3.0,
            ..Default::default()
        };
        let h = iterate(rig, &inv, &desired, &o, &mut |_, _, _| Ok(None)).unwrap();
        h.iterations.iter().map(|i| i.eta.clone()).collect()
    }

    fn worst(eta: &[f64]) -> f64 {
        eta.iter().fold(0.0f64, |a, b| a.max(*b))
    }

    #[test]
    fn suspension3_needs_iteration_and_converges_within_five() {
        let mut rig = suspension3().unwrap();
        // the thesis' orders for this rig (sec. 8.3.4): 9, 9 and 14
        let etas = campaign(&mut rig, vec![9, 9, 14]);
        // one linear solution is not enough: the gearbox load is off by more than the target
        assert!(worst(&etas[0]) > 3.0, "{etas:?}");
        assert!(etas.len() <= 6, "{etas:?}");
        assert!(worst(etas.last().unwrap()) < 3.0, "{etas:?}");
    }

    #[test]
    fn the_other_case_studies_converge_with_the_thesis_orders() {
        // sec. 8.4.2: 6th order on each wheel, 9th on each strain channel, 30 states
        let mut v4 = vehicle4().unwrap();
        let etas = campaign(&mut v4, vec![6, 6, 9, 9]);
        assert!(
            worst(&etas[0]) > 3.0 && worst(etas.last().unwrap()) < 3.0,
            "{etas:?}"
        );
        // sec. 8.5.2: 34 states over five channels
        let mut c5 = chassis5().unwrap();
        let etas = campaign(&mut c5, vec![6, 6, 7, 7, 8]);
        assert!(
            worst(&etas[0]) > 3.0 && worst(etas.last().unwrap()) < 3.0,
            "{etas:?}"
        );
        // sec. 8.2.3 used a 19th order model on 4 s at 256 Hz; 64 s allow a lower one
        let mut st = spring_tester().unwrap();
        let etas = campaign(&mut st, vec![12]);
        assert!(
            worst(&etas[0]) > 3.0 && worst(etas.last().unwrap()) < 3.0,
            "{etas:?}"
        );
    }

    #[test]
    fn the_linear_part_is_identifiable_and_the_nonlinearity_is_real() {
        // at 0.1 mm the mounts and cranks barely deflect and the valves never saturate: a
        // normal ARX model of order 8 predicts the responses within 0.5 %
        let lin = suspension3().unwrap();
        let u = drives(&lin, 64.0, 25.6, 0.1, 5);
        let y = lin.clone().play(&u).unwrap();
        let m = arx(&u, &y, &opts(Kind::Normal, 8)).unwrap();
        assert!(m.fit().iter().all(|f| *f < 0.5), "{:?}", m.fit());
        // doubling a 1 mm drive does not double the gearbox load: the isolator stiffens
        let u1 = drives(&lin, 16.0, 15.0, 1.0, 6);
        let u2 = u1.scale(2.0).unwrap();
        let (y1, y2) = (
            lin.clone().play(&u1).unwrap(),
            lin.clone().play(&u2).unwrap(),
        );
        let half: Vec<f64> = y2.channel(2).iter().map(|v| v / 2.0).collect();
        let dev = crate::metrics::eta(y1.channel(2), &half);
        assert!(dev > 3.0, "{dev}");
        // with the nonlinearity switched off the same doubling is linear within 1 %
        let flat = suspension3().unwrap().with_nonlinearity(0.0).unwrap();
        let u1 = drives(&lin, 16.0, 15.0, 0.3, 6);
        let (y1, y2) = (
            flat.clone().play(&u1).unwrap(),
            flat.clone().play(&u1.scale(2.0).unwrap()).unwrap(),
        );
        let half: Vec<f64> = y2.channel(2).iter().map(|v| v / 2.0).collect();
        let dev = crate::metrics::eta(y1.channel(2), &half);
        assert!(dev < 1.0, "{dev}");
    }

    #[test]
    fn every_preset_builds_plays_and_is_deterministic() {
        for name in ["spring_tester", "suspension3", "vehicle4", "chassis5"] {
            let rig = preset(name).unwrap();
            let u = drives(&rig, 4.0, 0.3 * rig.fs(), 1.0, 9);
            let a = rig.clone().play(&u).unwrap();
            let b = rig.clone().play(&u).unwrap();
            assert_eq!(a.len(), u.len());
            assert_eq!(a.channels(), rig.outputs());
            assert!(a
                .iter_channels()
                .zip(b.iter_channels())
                .all(|(x, y)| x == y));
            assert!(a.rms().iter().all(|r| *r > 0.0 && r.is_finite()), "{name}");
        }
        let e = preset("bench").unwrap_err().message;
        assert!(e.contains("spring_tester, suspension3"), "{e}");
    }
}
