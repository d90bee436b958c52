//! The presets of MODEL.md §10, shipped with sim-core and listed by the API.

use serde::Serialize;

use crate::scenario::{Analysis, Scenario};

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Preset {
    pub name: &'static str,
    pub description: &'static str,
    pub analysis: Analysis,
    /// The complete scenario, every default filled in.
    pub scenario: Scenario,
}

fn b737_mission() -> Scenario {
    let mut s = Scenario {
        duration_s: 40.0,
        ..Scenario::default()
    };
    s.engine.n2_rpm = vec![
        [0.0, 8500.0],
        [3.0, 8500.0],
        [8.0, 12000.0],
        [14.0, 12000.0],
        [18.0, 15183.0],
        [24.0, 15183.0],
        [30.0, 11000.0],
        [34.0, 10000.0],
        [40.0, 10000.0],
    ];
    s.load.power_kw = vec![
        [0.0, 20.0],
        [10.0, 20.0],
        [10.0, 40.0],
        [20.0, 40.0],
        [20.0, 30.0],
        [27.0, 30.0],
        [27.0, 45.0],
        [33.0, 45.0],
        [33.0, 25.0],
        [40.0, 25.0],
    ];
    s
}

/// Every preset, in the order of MODEL.md §10.
pub fn presets() -> Vec<Preset> {
    let transient = |name, description, scenario| Preset {
        name,
        description,
        analysis: Analysis::Transient,
        scenario,
    };

    let mut test_stand = Scenario {
        duration_s: 30.0,
        ..Scenario::default()
    };
    test_stand.engine.n2_rpm = vec![
        [0.0, 7651.25],
        [2.0, 7651.25],
        [7.375, 15302.49],
        [14.0, 15302.49],
        [19.375, 7651.25],
        [30.0, 7651.25],
    ];
    test_stand.load.power_kw = vec![[0.0, 30.0]];

    let mut load_steps = Scenario::default();
    load_steps.engine.n2_rpm = vec![[0.0, 10676.0]];
    load_steps.load.power_kw = vec![
        [0.0, 10.0],
        [5.0, 10.0],
        [5.0, 45.0],
        [12.0, 45.0],
        [12.0, 10.0],
        [20.0, 10.0],
    ];

    let mut pid_disconnect = b737_mission();
    pid_disconnect.controller.pid_disconnected = vec![
        [5.0, 6.5],
        [9.0, 10.5],
        [12.0, 13.5],
        [18.0, 19.5],
        [23.0, 24.5],
        [31.0, 32.5],
    ];

    let mut leaky_pump = b737_mission();
    leaky_pump.hydraulics.leakage_coefficient *= 3.0;

    let mut direct_drive = b737_mission();
    direct_drive.drive.carrier_ratio = 0.0;
    direct_drive.drive.ring_ratio = 1.0;
    direct_drive.drive.pump_ratio = 1.2;

    vec![
        transient(
            "b737-mission",
            "B737-300 (CFM56-3-B1) mission, 40 s: N2 from the 8500 rpm icing minimum to the \
             15183 rpm maximum and back, with load steps between 20 and 45 kW.",
            b737_mission(),
        ),
        transient(
            "test-stand",
            "The CSD manufacturer's acceptance test, 30 s: input speed 4300 → 8600 → 4300 rpm \
             at 800 rpm/s with 30 kW; must hold ±2 % within 6 s of each change.",
            test_stand,
        ),
        transient(
            "load-steps",
            "Constant 6000 input rpm, load steps 10 → 45 → 10 kW at 5 s and 12 s.",
            load_steps,
        ),
        transient(
            "pid-disconnect",
            "b737-mission with the PID cut out for 1.5 s at 5, 9, 12, 18, 23 and 31 s, as in \
             the paper's Fig. 8: the leakage droop of eq. (10) shows while it is out.",
            pid_disconnect,
        ),
        transient(
            "leaky-pump",
            "b737-mission with three times the default leakage coefficient (a worn unit).",
            leaky_pump,
        ),
        transient(
            "direct-drive",
            "b737-mission in the paper's simulated topology: all power through the hydraulic \
             units (carrier ratio 0, pump ratio 1.2).",
            direct_drive,
        ),
        Preset {
            name: "characteristic-table1",
            description: "The paper's Fig. 8 mechanical characteristics at the Table 1 input \
                          speeds and the eq. (11) minimum, 0 to 80 N·m.",
            analysis: Analysis::Characteristic,
            scenario: Scenario::default(),
        },
    ]
}

/// The preset of that name.
pub fn preset(name: &str) -> Option<Preset> {
    presets().into_iter().find(|p| p.name == name)
}
