//! The paper's studies re-run: Table IV, the inverse-kinematics comparison with measurement
//! errors (section 4.2), and the KPCA comparison (Fig. 7), each with a Markdown report.

pub mod experiment;
pub mod ik_compare;
pub mod ik_compare_report;
pub mod kpca_report;
pub mod kpca_study;
pub mod table4;
pub mod table4_report;
pub mod tables;

/// One line naming the machine a figure was measured on: CPU model and logical cores.
pub(crate) fn machine_description() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    format!("{cpu}, {cores} logical cores")
}
