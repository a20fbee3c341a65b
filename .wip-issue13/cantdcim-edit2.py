def edit(p, pairs):
    s=open(p).read()
    for a,b in pairs:
        assert s.count(a)==1, (p,a,s.count(a))
        s=s.replace(a,b)
    open(p,'w').write(s)
R='/work/wt/cantdcim/'
edit(R+'plant-sim/src/lib.rs',[('pub mod can_drives;\n','pub mod can_drives;\npub mod drive;\n')])
edit(R+'plant-sim/src/scenario.rs',[
('''    trajectory: TrajectorySpec,
    controller: ControllerSection,
}''','''    trajectory: TrajectorySpec,
    controller: ControllerSection,
    #[serde(default)]
    drive: Option<DriveSpec>,
}'''),
('''    /// Validated reference.
    pub trajectory: Trajectory,
''','''    /// Validated reference.
    pub trajectory: Trajectory,
    /// The drive chain between controller and plant (`[drive]`); `None`: the controller's
    /// torque reaches the plant at once and the `[sensor]` alone measures.
    pub drive: Option<DriveSpec>,
'''),
('''            trajectory,
            kd: file.controller.kd,''','''            trajectory,
            drive: file.drive,
            kd: file.controller.kd,'''),
('''        Sensor::new(&scenario.sensor, n_joints)
            .map_err(|error| fail("sensor", error.to_string()))?;''','''        Sensor::new(&scenario.sensor, n_joints)
            .map_err(|error| fail("sensor", error.to_string()))?;
        if let Some(drive) = &scenario.drive {
            drive.validate().map_err(|error| fail("drive", error))?;
        }'''),
])
s=open(R+'plant-sim/src/scenario.rs').read()
if 'use crate::drive::DriveSpec;' not in s:
    s=s.replace('use crate::sensor::', 'use crate::drive::DriveSpec;\nuse crate::sensor::',1)
open(R+'plant-sim/src/scenario.rs','w').write(s)
edit(R+'plant-sim/src/offline.rs',[
('''    let mut rig = Rig::new(scenario)
        .map_err(|error| anyhow::anyhow!("{}: plant: {error}", scenario.path.display()))?;
    let period = scenario.period;''','''    let mut rig = Rig::new(scenario)
        .map_err(|error| anyhow::anyhow!("{}: plant: {error}", scenario.path.display()))?;
    let mut chain = match &scenario.drive {
        Some(spec) => Some(
            DriveChain::new(spec, n_joints)
                .map_err(|error| anyhow::anyhow!("{}: drive: {error}", scenario.path.display()))?,
        ),
        None => None,
    };
    let mut tau_plant_nm = [0.0; MAX_JOINTS];
    let period = scenario.period;'''),
('''        let measurement = rig.measure(period);
        scenario''','''        let mut measurement = rig.measure(period);
        if let Some(chain) = &mut chain {
            // What the drives report at this SYNC.
            for joint_idx in 0..n_joints {
                let (q_rad, qd_rad_s) = chain.sample(
                    joint_idx,
                    measurement.q_rad[joint_idx],
                    measurement.qd_rad_s[joint_idx],
                    period.as_secs_f64(),
                );
                measurement.q_rad[joint_idx] = q_rad;
                measurement.qd_rad_s[joint_idx] = qd_rad_s;
            }
        }
        scenario'''),
('''        rig.apply(&output.tau_nm, period);
    }''','''        match &mut chain {
            Some(chain) => {
                // The RPDO carries ‰; the drive latches it at a later SYNC and its current
                // loop puts it on the joint.
                for joint_idx in 0..n_joints {
                    let commanded_nm = chain.quantise_torque(output.tau_nm[joint_idx]);
                    let latched_nm = chain.latch(joint_idx, commanded_nm);
                    tau_plant_nm[joint_idx] = chain.actuate(
                        joint_idx,
                        latched_nm,
                        q_true_rad[joint_idx],
                        period.as_secs_f64(),
                    );
                }
                rig.apply(&tau_plant_nm, period);
            }
            None => rig.apply(&output.tau_nm, period),
        }
    }'''),
('''use crate::plant::{Plant, PlantError, PlantState};''','''use crate::drive::DriveChain;
use crate::plant::{Plant, PlantError, PlantState};'''),
])
edit(R+'plant-sim/src/can_drives.rs',[
('''use crate::offline::Rig;''','''use crate::drive::DriveChain;
use crate::offline::Rig;'''),
('''            watchdog_timeout_ns: DEFAULT_WATCHDOG_TIMEOUT_NS,
        })
    }
}''','''            watchdog_timeout_ns: DEFAULT_WATCHDOG_TIMEOUT_NS,
        })
    }

    /// The scenario's drives: the scaling of its `[drive]` section, else [`Self::new`]'s.
    pub fn for_scenario(scenario: &Scenario) -> anyhow::Result<CanDrivesConfig> {
        let mut config = CanDrivesConfig::new()?;
        if let Some(drive) = &scenario.drive {
            config.scaling = drive.scaling().map_err(|error| {
                anyhow::anyhow!("{}: key `drive`: {error}", scenario.path.display())
            })?;
        }
        Ok(config)
    }
}'''),
('''    stats: CanDrivesStats,
    tau_nm: JointArray,
}''','''    stats: CanDrivesStats,
    tau_nm: JointArray,
    /// The scenario's drive chain (`[drive]`): the drives' velocity, current loop, ripple.
    chain: Option<DriveChain>,
}'''),
('''        let rig = Rig::new(scenario)
            .map_err(|error| anyhow::anyhow!("{}: plant: {error}", scenario.path.display()))?;''','''        let rig = Rig::new(scenario)
            .map_err(|error| anyhow::anyhow!("{}: plant: {error}", scenario.path.display()))?;
        let chain = match &scenario.drive {
            Some(spec) => {
                let chain = DriveChain::new(spec, n_joints).map_err(|error| {
                    anyhow::anyhow!("{}: key `drive`: {error}", scenario.path.display())
                })?;
                anyhow::ensure!(
                    chain.scaling() == config.scaling,
                    "{}: the drives' scaling {:?} differs from the scenario's [drive] {:?}",
                    scenario.path.display(),
                    config.scaling,
                    chain.scaling()
                );
                Some(chain)
            }
            None => None,
        };'''),
('''            tau_nm: [0.0; MAX_JOINTS],
        };''','''            tau_nm: [0.0; MAX_JOINTS],
            chain,
        };'''),
('''            for (joint_idx, drive) in self.drives.iter().enumerate() {
                self.tau_nm[joint_idx] = drive.applied_torque_nm();
            }''','''            let period_s = self.period.as_secs_f64();
            for (joint_idx, drive) in self.drives.iter().enumerate() {
                let latched_nm = drive.applied_torque_nm();
                self.tau_nm[joint_idx] = match &mut self.chain {
                    Some(chain) => chain.actuate(
                        joint_idx,
                        latched_nm,
                        self.rig.state().q_rad[joint_idx],
                        period_s,
                    ),
                    None => latched_nm,
                };
            }'''),
('''        let measurement = self.rig.measure(self.period);
        for (joint_idx, drive) in self.drives.iter_mut().enumerate() {
            let torque_nm = drive.applied_torque_nm();
            if drive
                .set_physical_state(
                    measurement.q_rad[joint_idx],
                    measurement.qd_rad_s[joint_idx],
                    torque_nm,
                )''','''        let measurement = self.rig.measure(self.period);
        let period_s = self.period.as_secs_f64();
        for (joint_idx, drive) in self.drives.iter_mut().enumerate() {
            let torque_nm = drive.applied_torque_nm();
            let (q_rad, qd_rad_s) = match &mut self.chain {
                Some(chain) => chain.sample(
                    joint_idx,
                    measurement.q_rad[joint_idx],
                    measurement.qd_rad_s[joint_idx],
                    period_s,
                ),
                None => (measurement.q_rad[joint_idx], measurement.qd_rad_s[joint_idx]),
            };
            if drive
                .set_physical_state(q_rad, qd_rad_s, torque_nm)'''),
('''    let mut config = CanDrivesConfig::new()?;
    config.watchdog_timeout_ns = watchdog_timeout_ns;''','''    let mut config = CanDrivesConfig::for_scenario(scenario)?;
    config.watchdog_timeout_ns = watchdog_timeout_ns;'''),
('''        config.watchdog_timeout_ns / 1_000_000,
        DEFAULT_COUNTS_PER_MOTOR_REV,
        DEFAULT_GEAR_RATIO,
        DEFAULT_RATED_TORQUE_MNM
    );''','''        config.watchdog_timeout_ns / 1_000_000,
        config.scaling.counts_per_motor_rev(),
        config.scaling.gear_ratio(),
        config.scaling.rated_torque_mnm()
    );'''),
])
