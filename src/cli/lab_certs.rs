//! `roller-hil lab-certs DIR`: the certificates of a lab's zenoh network
//! (see docs/lab-network.md). Parses and calls `io::lab_certs`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Args;

use roller_hil::io::lab_certs::{self, LabPlan, Role};

#[derive(Args, Debug)]
pub struct LabCertsArgs {
    /// Directory for the PEM files (kept: an existing ca.pem and ca.key issue the new certificates).
    pub dir: PathBuf,
    /// A name or address clients use to reach the router (repeatable; none: no router certificate).
    #[arg(long = "router-host")]
    pub router_hosts: Vec<String>,
    /// A rig: makes `bridge.<rig>` and `rig.<rig>` (repeatable).
    #[arg(long = "rig")]
    pub rigs: Vec<String>,
    /// An operator allowed to command rigs: `operator.<name>` (repeatable).
    #[arg(long = "operator")]
    pub operators: Vec<String>,
    /// A read-only client: `viewer.<name>` (repeatable).
    #[arg(long = "viewer")]
    pub viewers: Vec<String>,
    /// Days each certificate is valid from now.
    #[arg(long, default_value_t = 365)]
    pub days: u32,
}

pub fn run(a: LabCertsArgs) -> Result<ExitCode> {
    let mut clients = Vec::new();
    for r in &a.rigs {
        clients.push((Role::Bridge, r.clone()));
        clients.push((Role::Rig, r.clone()));
    }
    clients.extend(a.operators.iter().map(|n| (Role::Operator, n.clone())));
    clients.extend(a.viewers.iter().map(|n| (Role::Viewer, n.clone())));
    anyhow::ensure!(
        !clients.is_empty() || !a.router_hosts.is_empty(),
        "nothing to issue: name at least one --router-host, --rig, --operator or --viewer"
    );
    let plan =
        LabPlan { router_hosts: a.router_hosts, clients, days: a.days, not_before: time::OffsetDateTime::now_utc() };
    let issued =
        lab_certs::write_lab(&a.dir, &plan).with_context(|| format!("writing certificates in {}", a.dir.display()))?;
    for i in issued {
        eprintln!("{:<24} {}  {}", i.common_name, i.certificate.display(), i.private_key.display());
    }
    eprintln!("CA: {}", a.dir.join("ca.pem").display());
    Ok(ExitCode::SUCCESS)
}
