//! `ivslam audit`: the core's memory per component for a preset.

use anyhow::{bail, Result};
use ivslam_core::preset::PresetInfo;

/// Arguments of `ivslam audit`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Preset to audit: qvga (Cortex-M7, 1 MiB), vga or kitti (Cortex-A).
    #[arg(long, default_value = "qvga")]
    pub preset: String,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// The audit of one preset, as printed.
#[derive(serde::Serialize, Debug)]
pub struct Audit {
    /// Preset name.
    pub preset: &'static str,
    /// Largest image, px.
    pub width: usize,
    /// Largest image, px.
    pub height: usize,
    /// Components and bytes.
    pub components: Vec<(String, usize)>,
    /// Sum of components, bytes.
    pub state_bytes: usize,
    /// Stack reserved, bytes.
    pub stack_reserve_bytes: usize,
    /// Board RAM budget, bytes (0: none fixed).
    pub ram_budget_bytes: usize,
    /// Whether state + stack fit the budget (true when there is none).
    pub fits: bool,
}

/// Audits one preset.
pub fn audit(p: &PresetInfo) -> Audit {
    let state = p.state_bytes();
    Audit {
        preset: p.name,
        width: p.width,
        height: p.height,
        components: p
            .components
            .iter()
            .map(|c| (c.name.to_string(), c.bytes))
            .collect(),
        state_bytes: state,
        stack_reserve_bytes: p.stack_reserve_bytes,
        ram_budget_bytes: p.ram_budget_bytes,
        fits: p.ram_budget_bytes == 0 || state + p.stack_reserve_bytes <= p.ram_budget_bytes,
    }
}

fn kib(b: usize) -> String {
    format!("{:.1} KiB", b as f64 / 1024.0)
}

/// Renders the audit as a text table.
pub fn table(a: &Audit) -> String {
    let mut s = format!(
        "memory audit, preset {} ({}×{})\n",
        a.preset, a.width, a.height
    );
    let w = a
        .components
        .iter()
        .map(|c| c.0.len())
        .max()
        .unwrap_or(10)
        .max(22);
    s += &format!("{:<w$}  {:>12}  {:>12}\n", "component", "bytes", "");
    for (name, bytes) in &a.components {
        s += &format!("{name:<w$}  {bytes:>12}  {:>12}\n", kib(*bytes));
    }
    s += &format!(
        "{:<w$}  {:>12}  {:>12}\n",
        "total state",
        a.state_bytes,
        kib(a.state_bytes)
    );
    s += &format!(
        "{:<w$}  {:>12}  {:>12}\n",
        "stack reserve",
        a.stack_reserve_bytes,
        kib(a.stack_reserve_bytes)
    );
    if a.ram_budget_bytes > 0 {
        let used = a.state_bytes + a.stack_reserve_bytes;
        s += &format!(
            "{:<w$}  {:>12}  {:>12}  {} ({:.1} % used)\n",
            "RAM budget",
            a.ram_budget_bytes,
            kib(a.ram_budget_bytes),
            if a.fits { "fits" } else { "OVER BUDGET" },
            100.0 * used as f64 / a.ram_budget_bytes as f64
        );
    } else {
        s += "RAM budget: none fixed for this preset (Cortex-A class board)\n";
    }
    s
}

/// Runs `ivslam audit`.
pub fn run(args: &Args) -> Result<()> {
    let Some(p) = PresetInfo::by_name(&args.preset) else {
        let names: Vec<_> = ivslam_core::preset::ALL.iter().map(|p| p.name).collect();
        bail!(
            "unknown preset '{}'; choose one of: {}",
            args.preset,
            names.join(", ")
        );
    };
    let a = audit(p);
    if args.json {
        println!("{}", serde_json::to_string_pretty(&a)?);
    } else {
        print!("{}", table(&a));
    }
    if !a.fits {
        bail!("preset {} does not fit its RAM budget", p.name);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn qvga_fits_and_sums() {
        let a = audit(&ivslam_core::preset::qvga::INFO);
        assert!(a.fits);
        assert_eq!(
            a.state_bytes,
            a.components.iter().map(|c| c.1).sum::<usize>()
        );
        assert!(table(&a).contains("total state"));
    }

    #[test]
    fn unknown_preset_is_an_error() {
        let e = run(&Args {
            preset: "huge".into(),
            json: false,
        })
        .unwrap_err();
        assert!(e.to_string().contains("qvga"));
    }
}
