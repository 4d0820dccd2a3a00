//! `accuracy-cost --quick` end to end (tiny cells, runs of a few time units: about 5 minutes
//! on two free cores, so ignored by default):
//! `cargo test --release -p chute-e2e --test accuracy_cost -- --ignored`.
//! Every setting's three branches must complete and be judged together, the report must
//! hold every section and picture, and a second start must find every run completed in its
//! work folder and run none again (a killed study continues where it stopped).

use std::path::Path;
use std::process::Command;

use chute_e2e::program;
use chute_formats::testing::assert_success;

fn study(work: &Path, report: &Path) -> String {
    let out = Command::new(program("accuracy-cost"))
        .arg("--quick")
        .arg("--work")
        .arg(work)
        .arg("--output")
        .arg(report)
        .output()
        .unwrap();
    assert_success(&out);
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
#[ignore = "minutes: the quick mode of the accuracy-cost study"]
fn quick_study_judges_every_setting_and_a_second_start_runs_nothing_again() {
    let dir = tempfile::tempdir().unwrap();
    let (work, report) = (dir.path().join("work"), dir.path().join("accuracy-cost.md"));
    let first = study(&work, &report);
    assert!(first.contains("70 of 70 runs left"), "{first}");
    let text = std::fs::read_to_string(&report).unwrap();
    for section in [
        "## Recommendations",
        "## The plateau flows",
        "## Time step Δt = t_c/k",
        "## Contact stiffness",
        "## Neighbour skin",
        "## Precision",
        "## Output cadence",
        "## Coarse-graining",
        "## Hard cases",
    ] {
        assert!(text.contains(section), "no {section} in the report");
    }
    // Every setting of both flows has its row, judged (a verdict, not "not judged") and
    // costed (not "not run").
    for setting in [
        "Δt = t_c/25",
        "Δt = t_c/100",
        "k_n × 0.01",
        "k_n × 0.1",
        "skin 0.05 l",
        "skin 0.4 l",
        "f32 (GPU engine)",
    ] {
        assert!(
            text.contains(&format!("| {setting} |")),
            "no row of {setting}"
        );
    }
    assert!(
        !text.contains("| not judged") && !text.contains("| not run |"),
        "{text}"
    );
    // The CG groups need a common stretch of the reference, which runs of a few time units
    // may lack: either their pictures or the reason.
    assert!(
        text.contains("cg-frames-used-zeta-1.5.png") || text.contains("gave no common stretch"),
        "{text}"
    );
    // Each group's picture, or the sentence that says why it has none (tiny runs are often
    // not judged steady, and a setting without a verdict has no difference to draw).
    for (heading, flow, picture) in [
        ("Time step", "zeta-1.5", "timestep-zeta-1.5.png"),
        ("Contact stiffness", "zeta-1.01", "stiffness-zeta-1.01.png"),
        ("Neighbour skin", "zeta-1.5", "skin-zeta-1.5.png"),
        ("Precision", "zeta-1.5", "precision-zeta-1.5.png"),
    ] {
        let section = text
            .split("\n## ")
            .find(|s| s.starts_with(heading))
            .unwrap_or_else(|| panic!("no section {heading}"));
        if section.contains(picture) {
            assert!(
                dir.path().join("accuracy-cost").join(picture).exists(),
                "{picture} not written"
            );
        } else {
            assert!(
                section.contains(&format!("No figure for {flow}:")),
                "neither {picture} nor why it is missing in {heading}"
            );
        }
    }
    let second = study(&work, &report);
    assert!(
        second.contains("0 of 70 runs left") && second.contains("0 of 64 runs left"),
        "{second}"
    );
}
