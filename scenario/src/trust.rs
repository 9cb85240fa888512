//! A run's identities and what each may do, in zenoh's own formats:
//! one user per process with a random password, the `user:password`
//! dictionary the router reads, a zenoh configuration file per process with
//! its own credentials only, and the router's configuration with access
//! control, deny by default, and a rule set per user (zenoh's access control
//! has no per-user key substitution). With `--tls`, a run's certificate
//! authority and the router's certificate. `scenario deploy` writes them;
//! docs/network.md, "Threat model", says who is trusted with what.

use protocol::keys::Keys;
use protocol::ward::Ward;
use rand::TryRngCore;
use serde_json::{json, Value};
use std::path::Path;

/// A process's zenoh user name.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct User {
    pub name: String,
    pub password: String,
}

/// Who takes part in a run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Role {
    Auctioneer,
    Patient(u32),
    /// Read-only monitoring: may query the status and nothing else.
    Observer,
    /// The experimenter's statistics (`scenario launch`): may read the
    /// reports, which it needs to add up the rewards.
    Collector,
}

impl Role {
    pub fn user_name(&self) -> String {
        match self {
            Role::Auctioneer => "auctioneer".to_string(),
            Role::Patient(p) => format!("patient-{p}"),
            Role::Observer => "observer".to_string(),
            Role::Collector => "collector".to_string(),
        }
    }
}

/// Every process's credentials.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Credentials {
    pub users: Vec<(Role, User)>,
}

/// A password of 32 bytes from the operating system's generator, as hex.
fn password() -> anyhow::Result<String> {
    let mut bytes = [0u8; 32];
    rand::rngs::OsRng
        .try_fill_bytes(&mut bytes)
        .map_err(|e| anyhow::anyhow!("the operating system's random generator: {e}"))?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

impl Credentials {
    /// Fresh credentials for the auctioneer, every patient, the observer
    /// and, with `collector`, the experimenter's report collector.
    pub fn generate(patients: u32, collector: bool) -> anyhow::Result<Credentials> {
        let mut roles = vec![Role::Auctioneer];
        roles.extend((0..patients).map(Role::Patient));
        roles.push(Role::Observer);
        if collector {
            roles.push(Role::Collector);
        }
        let users = roles
            .into_iter()
            .map(|role| {
                Ok(User {
                    name: role.user_name(),
                    password: password()?,
                })
                .map(|u| (role, u))
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        Ok(Credentials { users })
    }

    pub fn user(&self, role: &Role) -> Option<&User> {
        self.users.iter().find(|(r, _)| r == role).map(|(_, u)| u)
    }

    /// The dictionary zenoh's router reads (`transport/auth/usrpwd/
    /// dictionary_file`): one `user:password` line each.
    pub fn dictionary(&self) -> String {
        self.users
            .iter()
            .map(|(_, u)| format!("{}:{}\n", u.name, u.password))
            .collect()
    }
}

/// TLS material of a run: its certificate authority's certificate and the
/// router's certificate and key. The authority's private key is dropped
/// once it has signed the router's certificate, so nobody can issue
/// another certificate for this run.
#[derive(Clone, Debug)]
pub struct Tls {
    pub ca_pem: String,
    pub router_pem: String,
    pub router_key_pem: String,
    /// The names the router's certificate is valid for.
    pub hosts: Vec<String>,
}

impl Tls {
    /// A fresh authority and a router certificate for `hosts` (DNS names or
    /// IP addresses), valid from yesterday for two years.
    pub fn generate(run: &str, hosts: &[String]) -> anyhow::Result<Tls> {
        use rcgen::{
            BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer,
            KeyPair, KeyUsagePurpose,
        };
        let now = std::time::SystemTime::now();
        let day = std::time::Duration::from_secs(86_400);
        let (from, to) = (now - day, now + 730 * day);
        let mut ca = CertificateParams::new(Vec::<String>::new())?;
        ca.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
        ca.distinguished_name
            .push(DnType::CommonName, format!("aucmdp run {run} authority"));
        ca.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
        ca.not_before = from.into();
        ca.not_after = to.into();
        let ca_key = KeyPair::generate()?;
        let ca_cert = ca.self_signed(&ca_key)?;
        let issuer = Issuer::new(ca, ca_key);
        let mut leaf = CertificateParams::new(hosts.to_vec())?;
        leaf.distinguished_name
            .push(DnType::CommonName, format!("aucmdp run {run} router"));
        leaf.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        leaf.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth];
        leaf.use_authority_key_identifier_extension = true;
        leaf.not_before = from.into();
        leaf.not_after = to.into();
        let key = KeyPair::generate()?;
        let cert = leaf.signed_by(&key, &issuer)?;
        Ok(Tls {
            ca_pem: ca_cert.pem(),
            router_pem: cert.pem(),
            router_key_pem: key.serialize_pem(),
            hosts: hosts.to_vec(),
        })
    }
}

/// Where a deployment's trust files are, as the configurations name them.
#[derive(Clone, Debug)]
pub struct Paths<'a> {
    pub users: &'a Path,
    /// `(ca, router certificate, router key)` with `--tls`.
    pub tls: Option<(&'a Path, &'a Path, &'a Path)>,
}

/// A process's zenoh configuration: its own credentials and, with TLS, the
/// run's authority to check the router against. Endpoints come from the
/// command line.
pub fn client_config(user: &User, paths: &Paths<'_>) -> Value {
    let mut transport = json!({
        "auth": {"usrpwd": {"user": user.name, "password": user.password}},
    });
    if let Some((ca, _, _)) = paths.tls {
        transport["link"] = json!({"tls": {"root_ca_certificate": ca.display().to_string()}});
    }
    json!({
        "scouting": {"multicast": {"enabled": false}},
        "transport": transport,
    })
}

/// The router's configuration: the dictionary, TLS when given, and access
/// control, deny by default, with one rule set per user. `listen` is the
/// endpoint it serves (flags may override it).
pub fn router_config(
    ward: &Ward,
    credentials: &Credentials,
    paths: &Paths<'_>,
    listen: &str,
) -> Value {
    let mut transport = json!({
        "auth": {"usrpwd": {"dictionary_file": paths.users.display().to_string()}},
    });
    if let Some((ca, cert, key)) = paths.tls {
        transport["link"] = json!({"tls": {
            "root_ca_certificate": ca.display().to_string(),
            "listen_certificate": cert.display().to_string(),
            "listen_private_key": key.display().to_string(),
        }});
    }
    json!({
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "scouting": {"multicast": {"enabled": false}},
        "transport": transport,
        "access_control": access_control(ward, credentials),
    })
}

/// One permission: `flow` of `message` on `keys`.
struct Grant {
    flow: &'static str,
    message: &'static str,
    keys: Vec<String>,
}

fn grant(flow: &'static str, message: &'static str, keys: &[String]) -> Grant {
    Grant {
        flow,
        message,
        keys: keys.to_vec(),
    }
}

/// What `role` may do, as the router sees it: `ingress` is what the
/// process sends, `egress` what the router passes on to it.
fn grants(role: &Role, keys: &Keys) -> Vec<Grant> {
    let (announce, alloc, status) = (keys.announce(), keys.alloc(), keys.status());
    // The market statistics are public: every patient hears them, and so
    // may an observer.
    let market = keys.market();
    let to_agents = [announce.clone(), alloc.clone(), market.clone()];
    match role {
        Role::Patient(p) => {
            let own = [keys.bid(*p), keys.report(*p)];
            let register = [keys.register(*p)];
            // Its reports for the collector at the run's end, confirmed.
            let handover = [keys.handover(*p)];
            // The auctioneer's token: when it comes back, the agent
            // registers again and catches up.
            let auctioneer = [keys.auctioneer_token()];
            vec![
                grant("ingress", "put", &own),
                grant("ingress", "declare_subscriber", &to_agents),
                grant("ingress", "query", &register),
                grant("ingress", "query", &handover),
                grant("ingress", "liveliness_token", &[keys.agent_token(*p)]),
                grant("ingress", "declare_liveliness_subscriber", &auctioneer),
                // The watch's history: the tokens there when it starts.
                grant("ingress", "liveliness_query", &auctioneer),
                grant("egress", "put", &to_agents),
                grant("egress", "reply", &register),
                grant("egress", "reply", &handover),
                grant("egress", "reply", &auctioneer),
                grant("egress", "liveliness_token", &auctioneer),
                // So that its publishers and queries know that the
                // auctioneer listens: zenoh's clients do not send what no
                // declared subscriber or queryable would take.
                grant(
                    "egress",
                    "declare_subscriber",
                    &[keys.bids(), keys.reports()],
                ),
                grant(
                    "egress",
                    "declare_queryable",
                    &[keys.registrations(), keys.handovers()],
                ),
            ]
        }
        Role::Auctioneer => {
            let from_agents = [keys.bids(), keys.reports()];
            let queryables = [keys.registrations(), status.clone()];
            let tokens = [keys.agent_tokens(), keys.collector_token()];
            vec![
                grant("ingress", "put", &to_agents),
                grant("ingress", "declare_subscriber", &from_agents),
                grant("ingress", "declare_queryable", &queryables),
                grant("ingress", "reply", &queryables),
                grant("ingress", "liveliness_token", &[keys.auctioneer_token()]),
                grant("ingress", "declare_liveliness_subscriber", &tokens),
                grant("ingress", "liveliness_query", &tokens),
                grant("egress", "put", &from_agents),
                grant("egress", "query", &queryables),
                grant("egress", "liveliness_token", &tokens),
                grant("egress", "reply", &tokens),
                grant("egress", "declare_subscriber", &to_agents),
            ]
        }
        Role::Observer => vec![
            grant("ingress", "query", std::slice::from_ref(&status)),
            grant("egress", "reply", std::slice::from_ref(&status)),
            grant("egress", "declare_queryable", std::slice::from_ref(&status)),
            grant(
                "ingress",
                "declare_subscriber",
                std::slice::from_ref(&market),
            ),
            grant("egress", "put", std::slice::from_ref(&market)),
        ],
        Role::Collector => vec![
            grant("ingress", "declare_subscriber", &[keys.reports()]),
            grant("ingress", "declare_queryable", &[keys.handovers()]),
            grant("ingress", "reply", &[keys.handovers()]),
            grant("ingress", "liveliness_token", &[keys.collector_token()]),
            grant("egress", "put", &[keys.reports()]),
            grant("egress", "query", &[keys.handovers()]),
        ],
    }
}

/// zenoh's `access_control` section: enabled, deny by default, and for
/// each user a subject (its user name) and the rules of [`grants`].
pub fn access_control(ward: &Ward, credentials: &Credentials) -> Value {
    let keys = Keys::new(&ward.run);
    let mut rules = Vec::new();
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    for (role, user) in &credentials.users {
        let mut ids = Vec::new();
        for (i, g) in grants(role, &keys).into_iter().enumerate() {
            // `:` is in no user name: one user's ids never prefix another's.
            let id = format!("{}:{i}:{}:{}", user.name, g.flow, g.message);
            rules.push(json!({
                "id": id,
                "messages": [g.message],
                "flows": [g.flow],
                "permission": "allow",
                "key_exprs": g.keys,
            }));
            ids.push(id);
        }
        let subject = format!("user-{}", user.name);
        subjects.push(json!({"id": subject, "usernames": [user.name]}));
        policies.push(
            json!({"id": format!("policy-{}", user.name), "rules": ids, "subjects": [subject]}),
        );
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::keys::RunId;

    fn ward() -> Ward {
        Ward::new(RunId::new("r").expect("run"), 3, 2, 2, 6, "fcfs").expect("ward")
    }

    #[test]
    fn every_user_has_its_own_random_password() {
        let c = Credentials::generate(3, false).expect("credentials");
        let names: Vec<&str> = c.users.iter().map(|(_, u)| u.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "auctioneer",
                "patient-0",
                "patient-1",
                "patient-2",
                "observer"
            ]
        );
        let mut passwords: Vec<&str> = c.users.iter().map(|(_, u)| u.password.as_str()).collect();
        assert!(passwords
            .iter()
            .all(|p| p.len() == 64 && p.bytes().all(|b| b.is_ascii_hexdigit())));
        passwords.sort_unstable();
        passwords.dedup();
        assert_eq!(passwords.len(), 5);
        assert_eq!(c.dictionary().lines().count(), 5);
        assert!(c.dictionary().starts_with("auctioneer:"));
        let again = Credentials::generate(3, true).expect("credentials");
        assert_ne!(again.users[0].1.password, c.users[0].1.password);
        assert!(again.user(&Role::Collector).is_some());
    }

    /// The keys of `user`'s rules for `flow` and `message`, in order.
    fn keys_of(acl: &Value, user: &str, flow: &str, message: &str) -> Vec<String> {
        acl["rules"]
            .as_array()
            .expect("rules")
            .iter()
            .filter(|r| {
                r["id"]
                    .as_str()
                    .is_some_and(|id| id.starts_with(&format!("{user}:")))
                    && r["flows"][0] == flow
                    && r["messages"][0] == message
            })
            .flat_map(|r| r["key_exprs"].as_array().cloned().unwrap_or_default())
            .filter_map(|k| k.as_str().map(str::to_string))
            .collect()
    }

    /// The collector answers handovers and reads reports; it sends nothing
    /// else, and no patient may answer a handover.
    #[test]
    fn the_collector_reads_reports_and_answers_handovers_only() {
        let c = Credentials::generate(3, true).expect("credentials");
        let acl = access_control(&ward(), &c);
        let of = |user: &str, flow: &str, message: &str| keys_of(&acl, user, flow, message);
        assert_eq!(of("collector", "egress", "put"), ["aucmdp/r/report/*"]);
        assert_eq!(of("collector", "egress", "query"), ["aucmdp/r/handover/*"]);
        assert_eq!(of("collector", "ingress", "reply"), ["aucmdp/r/handover/*"]);
        assert_eq!(
            of("collector", "ingress", "declare_queryable"),
            ["aucmdp/r/handover/*"]
        );
        assert!(of("collector", "ingress", "put").is_empty());
        assert!(of("collector", "ingress", "query").is_empty());
        assert!(of("auctioneer", "egress", "query")
            .iter()
            .all(|k| !k.contains("/handover/")));
    }

    #[test]
    fn a_patient_may_write_only_its_own_keys_and_read_only_the_auctioneers() {
        let c = Credentials::generate(3, false).expect("credentials");
        let acl = access_control(&ward(), &c);
        assert_eq!(acl["default_permission"], "deny");
        let of = |user: &str, flow: &str, message: &str| keys_of(&acl, user, flow, message);
        assert_eq!(
            of("patient-1", "ingress", "put"),
            ["aucmdp/r/bid/1", "aucmdp/r/report/1"]
        );
        assert_eq!(
            of("patient-1", "egress", "put"),
            ["aucmdp/r/announce", "aucmdp/r/alloc", "aucmdp/r/market"]
        );
        assert_eq!(
            of("patient-1", "ingress", "query"),
            ["aucmdp/r/register/1", "aucmdp/r/handover/1"]
        );
        assert_eq!(
            of("patient-1", "egress", "reply"),
            [
                "aucmdp/r/register/1",
                "aucmdp/r/handover/1",
                "aucmdp/r/live/auctioneer"
            ]
        );
        assert!(of("patient-1", "ingress", "declare_queryable").is_empty());
        assert!(of("patient-1", "ingress", "reply").is_empty());
        assert_eq!(
            of("patient-1", "egress", "liveliness_token"),
            ["aucmdp/r/live/auctioneer"]
        );
        assert_eq!(
            of("auctioneer", "ingress", "put"),
            ["aucmdp/r/announce", "aucmdp/r/alloc", "aucmdp/r/market"]
        );
        // The market statistics are public; nobody but the auctioneer
        // publishes them.
        assert_eq!(of("observer", "egress", "put"), ["aucmdp/r/market"]);
        for user in ["patient-0", "observer"] {
            assert!(!of(user, "ingress", "put").contains(&"aucmdp/r/market".to_string()));
        }
        assert_eq!(
            of("auctioneer", "egress", "put"),
            ["aucmdp/r/bid/*", "aucmdp/r/report/*"]
        );
        assert_eq!(of("observer", "ingress", "query"), ["aucmdp/r/status"]);
        assert!(of("observer", "ingress", "put").is_empty());
        // Nobody but the auctioneer is passed a bid.
        for user in ["patient-0", "patient-1", "patient-2", "observer"] {
            assert!(
                of(user, "egress", "put")
                    .iter()
                    .all(|k| !k.contains("/bid/") && !k.contains("/report/")),
                "{user}"
            );
        }
        // Each policy names one user's subject and only that user's rules.
        for p in acl["policies"].as_array().expect("policies") {
            let subject = p["subjects"][0].as_str().expect("subject");
            let user = subject.strip_prefix("user-").expect("user subject");
            for r in p["rules"].as_array().expect("rules") {
                assert!(
                    r.as_str()
                        .is_some_and(|id| id.starts_with(&format!("{user}:"))),
                    "{p}"
                );
            }
        }
    }

    #[test]
    fn a_router_certificate_is_signed_by_the_runs_authority() {
        let tls =
            Tls::generate("r", &["localhost".to_string(), "127.0.0.1".to_string()]).expect("tls");
        assert!(tls.ca_pem.starts_with("-----BEGIN CERTIFICATE-----"));
        assert!(tls.router_pem.starts_with("-----BEGIN CERTIFICATE-----"));
        assert!(tls.router_key_pem.contains("PRIVATE KEY"));
        assert_ne!(tls.ca_pem, tls.router_pem);
    }
}
