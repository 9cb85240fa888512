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
    /// A second router (`deploy --second-router`), on another host, that
    /// serves some of the patients and joins the first router: to the
    /// first it is one client that may do what those patients may.
    SecondRouter,
}

impl Role {
    pub fn user_name(&self) -> String {
        match self {
            Role::Auctioneer => "auctioneer".to_string(),
            Role::Patient(p) => format!("patient-{p}"),
            Role::Observer => "observer".to_string(),
            Role::Collector => "collector".to_string(),
            Role::SecondRouter => SECOND_ROUTER.to_string(),
        }
    }
}

/// The second router's user name, and its compose service's name.
pub const SECOND_ROUTER: &str = "router-b";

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
    /// Fresh credentials for the auctioneer, every patient, the observer,
    /// with `collector` the experimenter's report collector and with
    /// `second_router` the second router.
    pub fn generate(
        patients: u32,
        collector: bool,
        second_router: bool,
    ) -> anyhow::Result<Credentials> {
        let mut roles = vec![Role::Auctioneer];
        roles.extend((0..patients).map(Role::Patient));
        roles.push(Role::Observer);
        if collector {
            roles.push(Role::Collector);
        }
        if second_router {
            roles.push(Role::SecondRouter);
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
        self.dictionary_of(|_| true)
    }

    /// The dictionary of the users `role` admits only: the second router
    /// knows the passwords of the patients it serves, and no other.
    pub fn dictionary_of(&self, admits: impl Fn(&Role) -> bool) -> String {
        self.users
            .iter()
            .filter(|(r, _)| admits(r))
            .map(|(_, u)| format!("{}:{}\n", u.name, u.password))
            .collect()
    }
}

/// TLS material of a run: its certificate authority's certificate, the
/// router's certificate and key and, with a second router, that router's.
/// The authority's private key is dropped once it has signed them, so
/// nobody can issue another certificate for this run.
#[derive(Clone, Debug)]
pub struct Tls {
    pub ca_pem: String,
    pub router_pem: String,
    pub router_key_pem: String,
    /// The names the router's certificate is valid for.
    pub hosts: Vec<String>,
    pub second: Option<SecondCertificate>,
}

/// The second router's certificate and key, with a common name of its own
/// and valid for its own names only: it cannot pass for the first router.
#[derive(Clone, Debug)]
pub struct SecondCertificate {
    pub pem: String,
    pub key_pem: String,
    pub hosts: Vec<String>,
}

/// The common name of a run's router certificate: the second router's
/// access control knows the first router by it (on a TLS link the
/// certificate is the only proof of who is at the other end).
pub fn router_common_name(run: &str) -> String {
    format!("aucmdp run {run} router")
}

fn second_router_common_name(run: &str) -> String {
    format!("aucmdp run {run} {SECOND_ROUTER}")
}

impl Tls {
    /// A fresh authority and a router certificate for `hosts` (DNS names or
    /// IP addresses) and, with `second_hosts`, a second router's for those,
    /// valid from yesterday for two years.
    pub fn generate(
        run: &str,
        hosts: &[String],
        second_hosts: Option<&[String]>,
    ) -> anyhow::Result<Tls> {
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
        let leaf = |hosts: &[String], name: String| -> anyhow::Result<(String, String)> {
            let mut leaf = CertificateParams::new(hosts.to_vec())?;
            leaf.distinguished_name.push(DnType::CommonName, name);
            leaf.key_usages = vec![KeyUsagePurpose::DigitalSignature];
            leaf.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth];
            leaf.use_authority_key_identifier_extension = true;
            leaf.not_before = from.into();
            leaf.not_after = to.into();
            let key = KeyPair::generate()?;
            let cert = leaf.signed_by(&key, &issuer)?;
            Ok((cert.pem(), key.serialize_pem()))
        };
        let (router_pem, router_key_pem) = leaf(hosts, router_common_name(run))?;
        let second = match second_hosts {
            None => None,
            Some(h) => {
                let (pem, key_pem) = leaf(h, second_router_common_name(run))?;
                Some(SecondCertificate {
                    pem,
                    key_pem,
                    hosts: h.to_vec(),
                })
            }
        };
        Ok(Tls {
            ca_pem: ca_cert.pem(),
            router_pem,
            router_key_pem,
            hosts: hosts.to_vec(),
            second,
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
/// endpoint it serves (flags may override it). `behind` are the patients
/// the second router serves, if there is one.
pub fn router_config(
    ward: &Ward,
    credentials: &Credentials,
    paths: &Paths<'_>,
    listen: &str,
    behind: &[u32],
) -> Value {
    json!({
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "scouting": {"multicast": {"enabled": false}},
        "transport": router_transport(json!({"dictionary_file": paths.users.display().to_string()}), paths),
        "access_control": access_control(ward, credentials, behind),
    })
}

/// The second router's configuration: it serves the patients `behind`
/// (its dictionary, `paths.users`, holds theirs only), listens on
/// `listen` and joins the first router at `first` as the user `user`,
/// over TLS, checking the first router's certificate against the run's
/// authority. Its access control gives each of its patients their own
/// rules and lets through, to and from the first router (known by its
/// certificate's common name), only what those patients may receive and
/// send.
pub fn second_router_config(
    ward: &Ward,
    user: &User,
    paths: &Paths<'_>,
    listen: &str,
    first: &str,
    behind: &[u32],
) -> Value {
    let keys = Keys::new(&ward.run);
    let mut entries: Vec<(String, Value, Vec<Grant>)> = behind
        .iter()
        .map(|&p| {
            let name = Role::Patient(p).user_name();
            (
                name.clone(),
                json!({"usernames": [name]}),
                grants(&Role::Patient(p), &keys, &[]),
            )
        })
        .collect();
    // What the first router passes on to the patients here comes in from
    // it, and what they send goes out to it: their rules, flows turned.
    let upstream = merged(
        behind
            .iter()
            .flat_map(|&p| grants(&Role::Patient(p), &keys, &[])),
    )
    .into_iter()
    .map(|g| Grant {
        flow: if g.flow == "ingress" {
            "egress"
        } else {
            "ingress"
        },
        ..g
    })
    .collect();
    entries.push((
        "router".to_string(),
        json!({"cert_common_names": [router_common_name(ward.run.as_str())]}),
        upstream,
    ));
    let usrpwd = json!({
        "user": user.name,
        "password": user.password,
        "dictionary_file": paths.users.display().to_string(),
    });
    json!({
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "connect": {"endpoints": [first]},
        "scouting": {"multicast": {"enabled": false}},
        "transport": router_transport(usrpwd, paths),
        "access_control": rule_sets(entries),
    })
}

/// A router's `transport` section: its `usrpwd` authentication and, with
/// TLS, the authority it checks the other end against and its own
/// certificate.
fn router_transport(usrpwd: Value, paths: &Paths<'_>) -> Value {
    let mut transport = json!({"auth": {"usrpwd": usrpwd}});
    if let Some((ca, cert, key)) = paths.tls {
        transport["link"] = json!({"tls": {
            "root_ca_certificate": ca.display().to_string(),
            "listen_certificate": cert.display().to_string(),
            "listen_private_key": key.display().to_string(),
        }});
    }
    transport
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
/// process sends, `egress` what the router passes on to it. The second
/// router may do what the patients `behind` it may, and nothing else.
fn grants(role: &Role, keys: &Keys, behind: &[u32]) -> Vec<Grant> {
    let (announce, alloc, status) = (keys.announce(), keys.alloc(), keys.status());
    // The market statistics are public: every patient hears them, and so
    // may an observer.
    let market = keys.market();
    // The price rounds of `beliefs = "priced"` are public to the patients
    // (each patient's demand is not: its own key, as its bids).
    let to_agents = [
        announce.clone(),
        alloc.clone(),
        market.clone(),
        keys.prices(),
    ];
    match role {
        Role::Patient(p) => {
            let own = [keys.bid(*p), keys.report(*p), keys.demand(*p)];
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
                    &[keys.bids(), keys.reports(), keys.demands()],
                ),
                grant(
                    "egress",
                    "declare_queryable",
                    &[keys.registrations(), keys.handovers()],
                ),
            ]
        }
        Role::Auctioneer => {
            let from_agents = [keys.bids(), keys.reports(), keys.demands()];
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
        Role::SecondRouter => merged(
            behind
                .iter()
                .flat_map(|&p| grants(&Role::Patient(p), keys, &[])),
        ),
    }
}

/// `grants` with one grant per flow and message, in the order of first
/// appearance, each with its keys in order and once.
fn merged(grants: impl IntoIterator<Item = Grant>) -> Vec<Grant> {
    let mut out: Vec<Grant> = Vec::new();
    for g in grants {
        match out
            .iter_mut()
            .find(|o| o.flow == g.flow && o.message == g.message)
        {
            Some(o) => {
                for k in g.keys {
                    if !o.keys.contains(&k) {
                        o.keys.push(k);
                    }
                }
            }
            None => out.push(g),
        }
    }
    out
}

/// zenoh's `access_control` section: enabled, deny by default, and for
/// each user a subject (its user name) and the rules of [`grants`].
/// `behind` are the patients the second router serves, if there is one.
pub fn access_control(ward: &Ward, credentials: &Credentials, behind: &[u32]) -> Value {
    let keys = Keys::new(&ward.run);
    rule_sets(
        credentials
            .users
            .iter()
            .map(|(role, user)| {
                (
                    user.name.clone(),
                    json!({"usernames": [user.name]}),
                    grants(role, &keys, behind),
                )
            })
            .collect(),
    )
}

/// An `access_control` section, deny by default, with one policy per
/// `(name, subject, grants)`: the subject (zenoh's subject fields) and a
/// rule per grant, each rule's id prefixed by the name.
fn rule_sets(entries: Vec<(String, Value, Vec<Grant>)>) -> Value {
    let mut rules = Vec::new();
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    for (name, mut subject, grants) in entries {
        let mut ids = Vec::new();
        for (i, g) in grants.into_iter().enumerate() {
            // `:` is in no user name: one user's ids never prefix another's.
            let id = format!("{name}:{i}:{}:{}", g.flow, g.message);
            rules.push(json!({
                "id": id,
                "messages": [g.message],
                "flows": [g.flow],
                "permission": "allow",
                "key_exprs": g.keys,
            }));
            ids.push(id);
        }
        // A user's subject is `user-NAME`; a certificate's `certificate-NAME`.
        let kind = if subject.get("usernames").is_some() {
            "user"
        } else {
            "certificate"
        };
        let subject_id = format!("{kind}-{name}");
        subject["id"] = json!(subject_id);
        subjects.push(subject);
        policies
            .push(json!({"id": format!("policy-{name}"), "rules": ids, "subjects": [subject_id]}));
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
        let c = Credentials::generate(3, false, false).expect("credentials");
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
        let again = Credentials::generate(3, true, false).expect("credentials");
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
        let c = Credentials::generate(3, true, false).expect("credentials");
        let acl = access_control(&ward(), &c, &[]);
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
        let c = Credentials::generate(3, false, false).expect("credentials");
        let acl = access_control(&ward(), &c, &[]);
        assert_eq!(acl["default_permission"], "deny");
        let of = |user: &str, flow: &str, message: &str| keys_of(&acl, user, flow, message);
        assert_eq!(
            of("patient-1", "ingress", "put"),
            ["aucmdp/r/bid/1", "aucmdp/r/report/1", "aucmdp/r/demand/1"]
        );
        assert_eq!(
            of("patient-1", "egress", "put"),
            [
                "aucmdp/r/announce",
                "aucmdp/r/alloc",
                "aucmdp/r/market",
                "aucmdp/r/prices"
            ]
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
            [
                "aucmdp/r/announce",
                "aucmdp/r/alloc",
                "aucmdp/r/market",
                "aucmdp/r/prices"
            ]
        );
        // The market statistics are public; nobody but the auctioneer
        // publishes them.
        assert_eq!(of("observer", "egress", "put"), ["aucmdp/r/market"]);
        for user in ["patient-0", "observer"] {
            assert!(!of(user, "ingress", "put").contains(&"aucmdp/r/market".to_string()));
        }
        assert_eq!(
            of("auctioneer", "egress", "put"),
            ["aucmdp/r/bid/*", "aucmdp/r/report/*", "aucmdp/r/demand/*"]
        );
        assert_eq!(of("observer", "ingress", "query"), ["aucmdp/r/status"]);
        assert!(of("observer", "ingress", "put").is_empty());
        // Nobody but the auctioneer is passed a bid or a demand.
        for user in ["patient-0", "patient-1", "patient-2", "observer"] {
            assert!(
                of(user, "egress", "put")
                    .iter()
                    .all(|k| !k.contains("/bid/")
                        && !k.contains("/report/")
                        && !k.contains("/demand/")),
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

    /// To the first router, the second is one user that may do what its
    /// patients may; the second gives each of its patients their own
    /// rules, admits no one else, and takes from and gives to the first
    /// router (known by its certificate's name) what its patients may
    /// receive and send, flows turned.
    #[test]
    fn the_second_router_may_do_what_its_patients_may_and_no_more() {
        let c = Credentials::generate(3, false, true).expect("credentials");
        assert_eq!(
            c.dictionary_of(|r| matches!(r, Role::Patient(p) if *p >= 1))
                .lines()
                .map(|l| l.split(':').next().unwrap_or(""))
                .collect::<Vec<_>>(),
            ["patient-1", "patient-2"]
        );
        let acl = access_control(&ward(), &c, &[1, 2]);
        let of = |user: &str, flow: &str, message: &str| keys_of(&acl, user, flow, message);
        assert_eq!(
            of("router-b", "ingress", "put"),
            [
                "aucmdp/r/bid/1",
                "aucmdp/r/report/1",
                "aucmdp/r/demand/1",
                "aucmdp/r/bid/2",
                "aucmdp/r/report/2",
                "aucmdp/r/demand/2"
            ]
        );
        assert_eq!(
            of("router-b", "egress", "put"),
            [
                "aucmdp/r/announce",
                "aucmdp/r/alloc",
                "aucmdp/r/market",
                "aucmdp/r/prices"
            ]
        );
        assert_eq!(
            of("router-b", "ingress", "liveliness_token"),
            ["aucmdp/r/live/agent/1", "aucmdp/r/live/agent/2"]
        );
        for (flow, message) in [("egress", "put"), ("ingress", "put"), ("ingress", "query")] {
            assert!(
                of("router-b", flow, message)
                    .iter()
                    .all(|k| !k.ends_with("/0")),
                "patient 0 is not behind the second router: {flow} {message}"
            );
        }
        assert!(of("router-b", "ingress", "declare_queryable").is_empty());

        let user = c
            .user(&Role::SecondRouter)
            .expect("the second router's user");
        let (ca, cert, key) = (Path::new("/t/ca"), Path::new("/t/b"), Path::new("/t/bk"));
        let config = second_router_config(
            &ward(),
            user,
            &Paths {
                users: Path::new("/t/users-b"),
                tls: Some((ca, cert, key)),
            },
            "tls/0.0.0.0:7447",
            "tls/router:7447",
            &[1, 2],
        );
        assert_eq!(config["mode"], "router");
        assert_eq!(config["connect"]["endpoints"], json!(["tls/router:7447"]));
        let usrpwd = &config["transport"]["auth"]["usrpwd"];
        assert_eq!(usrpwd["user"], "router-b");
        assert_eq!(usrpwd["password"], user.password.as_str());
        assert_eq!(usrpwd["dictionary_file"], "/t/users-b");
        assert_eq!(
            config["transport"]["link"]["tls"]["listen_certificate"],
            "/t/b"
        );
        let b = &config["access_control"];
        assert_eq!(b["default_permission"], "deny");
        let subjects: Vec<&Value> = b["subjects"].as_array().expect("subjects").iter().collect();
        assert_eq!(
            subjects,
            [
                &json!({"id": "user-patient-1", "usernames": ["patient-1"]}),
                &json!({"id": "user-patient-2", "usernames": ["patient-2"]}),
                &json!({"id": "certificate-router", "cert_common_names": ["aucmdp run r router"]}),
            ]
        );
        let of_b = |user: &str, flow: &str, message: &str| keys_of(b, user, flow, message);
        assert_eq!(
            of_b("patient-2", "ingress", "put"),
            ["aucmdp/r/bid/2", "aucmdp/r/report/2", "aucmdp/r/demand/2"]
        );
        assert_eq!(
            of_b("router", "egress", "put"),
            of("router-b", "ingress", "put"),
            "the patients' bids go out to the first router"
        );
        assert_eq!(
            of_b("router", "ingress", "put"),
            of("router-b", "egress", "put"),
            "what the patients hear comes in from it"
        );
        assert!(of_b("router", "ingress", "query").is_empty());
        assert!(of_b("router", "egress", "reply").is_empty());
    }

    #[test]
    fn the_second_routers_certificate_is_its_own() {
        let first = ["localhost".to_string(), "router".to_string()];
        let tls = Tls::generate("r", &first, Some(&["router-b".to_string()])).expect("tls");
        let second = tls.second.expect("the second router's certificate");
        assert_eq!(second.hosts, ["router-b"]);
        assert_ne!(second.pem, tls.router_pem);
        assert_ne!(second.key_pem, tls.router_key_pem);
        assert!(Tls::generate("r", &first, None)
            .expect("tls")
            .second
            .is_none());
    }

    #[test]
    fn a_router_certificate_is_signed_by_the_runs_authority() {
        let tls = Tls::generate(
            "r",
            &["localhost".to_string(), "127.0.0.1".to_string()],
            None,
        )
        .expect("tls");
        assert!(tls.ca_pem.starts_with("-----BEGIN CERTIFICATE-----"));
        assert!(tls.router_pem.starts_with("-----BEGIN CERTIFICATE-----"));
        assert!(tls.router_key_pem.contains("PRIVATE KEY"));
        assert_ne!(tls.ca_pem, tls.router_pem);
    }
}
