//! The cross-check against LAMMPS (issue 25): `scripts/compare-lammps --check` runs chute-sim
//! and LAMMPS (`gran/hooke/history`, 2 MPI processes) from one state, chute's inserted layer
//! after its first step, on scenes/lammps-check.toml and on its frictionless twin for
//! 1.2 √(d/g), and fails when the two differ beyond the tolerances of
//! scripts/compare_lammps.py: frictionless to round-off (positions within the f32 resolution
//! of chute's frames, ⟨v_x⟩ and the KE within 1e-10), with friction within what the two
//! codes' known difference of the contact law gives (docs/sim.md, "The LAMMPS cross-check",
//! has the measurement behind each tolerance). LAMMPS and Open MPI are installed by
//! scripts/install-deps (or by the script itself) where missing. About 10 s on two cores.

use std::process::Command;

use chute_e2e::{program, repository};

#[test]
fn chute_and_lammps_agree_from_one_state() {
    let dir = tempfile::tempdir().unwrap();
    let output = Command::new("bash")
        .arg(repository().join("scripts/compare-lammps"))
        .arg("--check")
        .arg("--work")
        .arg(dir.path())
        .env("CHUTE_SIM", program("chute-sim"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        output.status.success(),
        "compare-lammps --check failed\nstdout:\n{stdout}\nstderr:\n{stderr}"
    );
    // Both cases were compared, each on all three measures.
    for case in ["frictionless", "frictional"] {
        for measure in ["position", "mean_vx", "kinetic_energy"] {
            assert!(
                stdout
                    .lines()
                    .any(|l| l.contains(case) && l.contains(measure) && l.ends_with(" ok")),
                "no passed {case} {measure} line in\n{stdout}"
            );
        }
    }
    assert!(dir.path().join("check.md").exists());
    assert!(dir.path().join("check-divergence.png").exists());
}
