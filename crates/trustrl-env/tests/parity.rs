//! Parity with Gymnasium 1.4.0: replays every file in `../shared/parity/` (beside the workspace root).

use std::path::PathBuf;
use trustrl_env::parity::{check_file, OBS_TOL};

fn parity_dir() -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/parity");
    assert!(
        dir.is_dir(),
        "parity reference data missing: expected {} (the shared/ folder beside the workspace root)",
        dir.display()
    );
    dir
}

fn check(name: &str) {
    let path = parity_dir().join(name);
    let r = check_file(&path).unwrap_or_else(|e| panic!("{e}"));
    assert!(r.ok(), "{name}: {} mismatches, first: {:#?}", r.mismatches.len(), r.mismatches);
    assert!(r.steps > 0, "{name}: nothing compared");
    assert!(r.max_obs_delta <= OBS_TOL);
}

#[test]
fn cartpole() {
    check("CartPole-v1.json");
}
#[test]
fn pendulum() {
    check("Pendulum-v1.json");
}
#[test]
fn mountain_car() {
    check("MountainCar-v0.json");
}
#[test]
fn mountain_car_continuous() {
    check("MountainCarContinuous-v0.json");
}
#[test]
fn acrobot() {
    check("Acrobot-v1.json");
}
#[test]
fn cliff_walking_table() {
    check("CliffWalking-v1.table.json");
}
#[test]
fn frozen_lake_tables() {
    check("FrozenLake-v1.table.json");
    check("FrozenLake-v1-not-slippery.table.json");
    check("FrozenLake8x8-v1.table.json");
}
#[test]
fn taxi_table() {
    check("Taxi-v4.table.json");
}

#[test]
fn every_shared_file_is_covered_and_passes() {
    let mut n = 0;
    for entry in std::fs::read_dir(parity_dir()).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "json") {
            let r = check_file(&path).unwrap_or_else(|e| panic!("{e}"));
            assert!(r.ok(), "{}: {:?}", path.display(), r.mismatches);
            n += 1;
        }
    }
    assert!(n >= 10, "expected the 10 reference files, found {n}");
}
