//! `dockd --check`: what can be checked about the configuration's addresses on this machine.
//!
//! `dock_config` refuses what can never work wherever the file runs (a `listen` address that
//! never receives what `[scanner.cola2] host` is told to send to). Whether an address belongs to
//! this machine depends on the machine and on the moment (an interface may come up after
//! dockd is checked), so those findings are warnings, not errors.

use std::net::{IpAddr, SocketAddr, UdpSocket};

use dock_config::Config;

/// Whether `ip` is an address of this machine now: binding a UDP socket to it (port 0, nothing
/// sent) fails with "address not available" otherwise.
pub fn is_local(ip: IpAddr) -> bool {
    ip.is_unspecified() || UdpSocket::bind(SocketAddr::new(ip, 0)).is_ok()
}

/// One warning line per address of `config` that dockd would bind, or tell a scanner to send
/// to, but that `local` says is not an address of this machine.
pub fn address_warnings(config: &Config, local: impl Fn(IpAddr) -> bool) -> Vec<String> {
    let mut out = Vec::new();
    let api = config.api.listen;
    if !local(api.ip()) {
        out.push(format!(
            "api.listen {api} is not an address of this machine (now): dockd cannot bind it \
             until an interface has it"
        ));
    }
    for (i, s) in config.scanners.iter().enumerate() {
        if !local(s.listen.ip()) {
            out.push(format!(
                "scanner[{i}].listen {} (scanner {}) is not an address of this machine (now): \
                 dockd cannot bind it until an interface has it",
                s.listen, s.name
            ));
        }
        // With a specific listen address dock_config has made host equal to it; with 0.0.0.0
        // the host is this machine's address as the scanner reaches it, which may be a NAT.
        if let Some(c) = &s.cola2
            && s.listen.ip().is_unspecified()
            && !local(IpAddr::V4(c.host))
        {
            out.push(format!(
                "scanner[{i}].cola2.host {} (scanner {}) is not an address of this machine \
                 (now): the scanner would send its data output elsewhere, unless a router \
                 forwards it here",
                c.host, s.name
            ));
        }
    }
    out
}

/// A warning when `api.socket_group` names a group this machine's group database does not
/// have (now): dockd would refuse to start. A numeric GID needs no lookup.
pub fn group_warning(config: &Config) -> Option<String> {
    let Some(dock_config::SocketGroup::Name(name)) = &config.api.socket_group else {
        return None;
    };
    match crate::stream::lookup_group(name) {
        Ok(Some(_)) => None,
        Ok(None) => Some(format!(
            "api.socket_group {name:?} is not a group on this machine (now): dockd cannot \
             start until it exists (groupadd --system {name})"
        )),
        Err(e) => Some(format!(
            "api.socket_group {name:?}: cannot look it up on this machine: {e}"
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = include_str!("../../../config/dockd.toml");

    #[test]
    fn loopback_is_local_and_a_documentation_address_is_not() {
        assert!(is_local("127.0.0.1".parse().unwrap()));
        assert!(is_local("0.0.0.0".parse().unwrap()));
        // 192.0.2.0/24 is reserved for documentation (RFC 5737): no machine has it.
        assert!(!is_local("192.0.2.1".parse().unwrap()));
    }

    #[test]
    fn the_shipped_example_has_no_warnings_here() {
        let c = dock_config::parse(BASE, "dockd.toml").unwrap();
        assert!(address_warnings(&c, is_local).is_empty());
    }

    #[test]
    fn a_socket_group_this_machine_lacks_is_a_warning() {
        let with = |group: &str| {
            let text = BASE.replace(
                "[api]\n",
                &format!("[api]\nsocket = \"/run/dockd/api.sock\"\nsocket_group = {group:?}\n"),
            );
            dock_config::parse(&text, "t").unwrap()
        };
        let w = group_warning(&with("dockd-no-such-group")).unwrap();
        assert!(
            w.starts_with("api.socket_group \"dockd-no-such-group\" is not a group"),
            "{w}"
        );
        // Every machine has group 0 by name, and a GID needs no lookup.
        assert_eq!(group_warning(&with("root")), None);
        assert_eq!(group_warning(&with("4242")), None);
        assert_eq!(group_warning(&dock_config::parse(BASE, "t").unwrap()), None);
    }

    #[test]
    fn addresses_not_on_this_machine_are_named_by_key() {
        let text = BASE
            .replace("listen = \"127.0.0.1:6060\"", "listen = \"192.0.2.7:6060\"")
            .replace("listen = \"127.0.0.1:7070\"", "listen = \"192.0.2.8:7070\"");
        let c = dock_config::parse(&text, "t").unwrap();
        let w = address_warnings(&c, is_local);
        assert_eq!(w.len(), 2, "{w:?}");
        assert!(
            w[0].starts_with("api.listen 192.0.2.8:7070 is not an address"),
            "{w:?}"
        );
        assert!(
            w[1].starts_with("scanner[0].listen 192.0.2.7:6060 (scanner front)"),
            "{w:?}"
        );
    }

    #[test]
    fn a_cola2_host_not_on_this_machine_is_a_warning_with_listen_on_every_address() {
        let text = BASE
            .replace("listen = \"127.0.0.1:6060\"", "listen = \"0.0.0.0:6060\"")
            .replace(
                "# [scanner.cola2]\n# address = \"192.168.1.10:2122\"     # the scanner's CoLa2 service\n# host = \"192.168.1.100\"",
                "[scanner.cola2]\naddress = \"192.0.2.10:2122\"\nhost = \"192.0.2.100\"",
            );
        let c = dock_config::parse(&text, "t").unwrap();
        assert!(c.scanners[0].cola2.is_some());
        let w = address_warnings(&c, is_local);
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(
            w[0].starts_with("scanner[0].cola2.host 192.0.2.100 (scanner front)"),
            "{w:?}"
        );
        // On a machine that has the address, nothing to say.
        assert!(address_warnings(&c, |_| true).is_empty());
    }
}
