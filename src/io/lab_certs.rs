//! Certificates for a lab's zenoh network with mutual TLS: one lab CA, the
//! router's server certificate, and one client certificate per bridge, rig
//! controller, operator and viewer. The router's access control
//! (`launch/lab-router.json5`) keys on the client certificate's common
//! name, so the names here are the contract: `bridge.<rig>`, `rig.<rig>`,
//! `operator.<name>`, `viewer.<name>`.
//!
//! A directory that already holds `ca.pem` and `ca.key` keeps its CA: new
//! certificates are issued by it, so adding an operator does not re-key the
//! lab. Private keys are written owner-only (0600). This module writes
//! files; it never opens a socket.

use std::io::Write;
use std::path::{Path, PathBuf};

use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair, KeyUsagePurpose,
};

/// A failure to make or write a certificate, naming the file.
#[derive(Debug, thiserror::Error)]
pub enum CertError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{what}: {source}")]
    Rcgen { what: String, source: rcgen::Error },
    #[error("`{0}`: a name must be 1-64 letters, digits, `-` or `_`")]
    BadName(String),
}

/// What a client certificate is for; its common name is `<role>.<name>`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The bridge of one rig: publishes under `roller/<rig>/**`.
    Bridge,
    /// The rig controller (or emulator) of one rig: measured data and its CAN bus.
    Rig,
    /// May command rigs (`roller/<rig>/rig/command`).
    Operator,
    /// May only subscribe and read status.
    Viewer,
}

impl Role {
    pub fn name(self) -> &'static str {
        match self {
            Role::Bridge => "bridge",
            Role::Rig => "rig",
            Role::Operator => "operator",
            Role::Viewer => "viewer",
        }
    }
}

/// The certificates to make.
#[derive(Debug, Clone)]
pub struct LabPlan {
    /// DNS names or IP addresses clients use to reach the router (its SANs).
    pub router_hosts: Vec<String>,
    /// `(role, name)` of every client certificate.
    pub clients: Vec<(Role, String)>,
    /// Validity from `not_before`.
    pub days: u32,
    pub not_before: time::OffsetDateTime,
}

/// One written certificate.
#[derive(Debug, Clone, PartialEq)]
pub struct Issued {
    pub common_name: String,
    pub certificate: PathBuf,
    pub private_key: PathBuf,
}

/// The common name of a client certificate.
pub fn common_name(role: Role, name: &str) -> Result<String, CertError> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_');
    if !ok {
        return Err(CertError::BadName(name.to_string()));
    }
    Ok(format!("{}.{name}", role.name()))
}

fn rc(what: &str) -> impl FnOnce(rcgen::Error) -> CertError + '_ {
    move |source| CertError::Rcgen { what: what.to_string(), source }
}

fn write(path: &Path, text: &str, private: bool) -> Result<(), CertError> {
    use std::os::unix::fs::OpenOptionsExt;
    let io = |source| CertError::Io { path: path.to_path_buf(), source };
    let mut o = std::fs::OpenOptions::new();
    o.write(true).create(true).truncate(true).mode(if private { 0o600 } else { 0o644 });
    let mut f = o.open(path).map_err(io)?;
    f.write_all(text.as_bytes()).map_err(io)
}

fn read(path: &Path) -> Result<String, CertError> {
    std::fs::read_to_string(path).map_err(|source| CertError::Io { path: path.to_path_buf(), source })
}

fn params(sans: Vec<String>, cn: &str, plan: &LabPlan) -> Result<CertificateParams, CertError> {
    let mut p = CertificateParams::new(sans).map_err(rc(cn))?;
    p.distinguished_name.push(DnType::CommonName, cn);
    p.distinguished_name.push(DnType::OrganizationName, "roller-hil lab");
    p.not_before = plan.not_before;
    p.not_after = plan.not_before + time::Duration::days(i64::from(plan.days));
    Ok(p)
}

/// The lab CA in `dir`: the existing one, or a new one written there.
fn lab_ca(dir: &Path, plan: &LabPlan) -> Result<Issuer<'static, KeyPair>, CertError> {
    let (cert_path, key_path) = (dir.join("ca.pem"), dir.join("ca.key"));
    if cert_path.exists() && key_path.exists() {
        let key = KeyPair::from_pem(&read(&key_path)?).map_err(rc("ca.key"))?;
        return Issuer::from_ca_cert_pem(&read(&cert_path)?, key).map_err(rc("ca.pem"));
    }
    let mut p = params(Vec::new(), "roller-hil lab CA", plan)?;
    p.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    p.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign, KeyUsagePurpose::DigitalSignature];
    let key = KeyPair::generate().map_err(rc("CA key"))?;
    let cert = p.self_signed(&key).map_err(rc("CA certificate"))?;
    write(&key_path, &key.serialize_pem(), true)?;
    write(&cert_path, &cert.pem(), false)?;
    Ok(Issuer::new(p, key))
}

/// Issues one leaf certificate and writes `<file>.pem` and `<file>.key`.
fn leaf(
    dir: &Path,
    file: &str,
    mut p: CertificateParams,
    usage: ExtendedKeyUsagePurpose,
    ca: &Issuer<'_, KeyPair>,
) -> Result<Issued, CertError> {
    p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
    p.extended_key_usages = vec![usage];
    let key = KeyPair::generate().map_err(rc(file))?;
    let cert = p.signed_by(&key, ca).map_err(rc(file))?;
    let issued = Issued {
        common_name: file.to_string(),
        certificate: dir.join(format!("{file}.pem")),
        private_key: dir.join(format!("{file}.key")),
    };
    write(&issued.private_key, &key.serialize_pem(), true)?;
    write(&issued.certificate, &cert.pem(), false)?;
    Ok(issued)
}

/// Writes the CA (unless `dir` has one), the router's certificate
/// (`router.pem`/`router.key`) and every client's (`<cn>.pem`/`<cn>.key`).
pub fn write_lab(dir: &Path, plan: &LabPlan) -> Result<Vec<Issued>, CertError> {
    std::fs::create_dir_all(dir).map_err(|source| CertError::Io { path: dir.to_path_buf(), source })?;
    let names: Vec<String> =
        plan.clients.iter().map(|(role, name)| common_name(*role, name)).collect::<Result<_, _>>()?;
    let ca = lab_ca(dir, plan)?;
    let mut out = Vec::with_capacity(names.len() + 1);
    if !plan.router_hosts.is_empty() {
        let p = params(plan.router_hosts.clone(), "router", plan)?;
        out.push(leaf(dir, "router", p, ExtendedKeyUsagePurpose::ServerAuth, &ca)?);
    }
    for cn in names {
        let p = params(Vec::new(), &cn, plan)?;
        out.push(leaf(dir, &cn, p, ExtendedKeyUsagePurpose::ClientAuth, &ca)?);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn plan(clients: Vec<(Role, String)>) -> LabPlan {
        LabPlan {
            router_hosts: vec!["127.0.0.1".into(), "localhost".into()],
            clients,
            days: 30,
            not_before: time::OffsetDateTime::UNIX_EPOCH + time::Duration::days(20_000),
        }
    }

    #[test]
    fn names_are_checked_and_a_second_call_keeps_the_ca() {
        assert!(matches!(common_name(Role::Operator, "a b"), Err(CertError::BadName(_))));
        assert!(matches!(common_name(Role::Rig, ""), Err(CertError::BadName(_))));
        assert_eq!(common_name(Role::Bridge, "rig1").unwrap(), "bridge.rig1");
        let dir = std::env::temp_dir().join(format!("roller-certs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let first = write_lab(&dir, &plan(vec![(Role::Bridge, "rig1".into())])).unwrap();
        assert_eq!(first.iter().map(|i| i.common_name.as_str()).collect::<Vec<_>>(), ["router", "bridge.rig1"]);
        let ca = std::fs::read_to_string(dir.join("ca.pem")).unwrap();
        write_lab(&dir, &plan(vec![(Role::Operator, "alice".into())])).unwrap();
        assert_eq!(std::fs::read_to_string(dir.join("ca.pem")).unwrap(), ca, "the CA was re-keyed");
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(dir.join("operator.alice.key")).unwrap().permissions().mode();
        assert_eq!(mode & 0o077, 0, "a private key is readable by others");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
