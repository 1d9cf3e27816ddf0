//! The Zenoh link (`jointwatch bridge zenoh`, cargo feature `zenoh`) between two iceoryx2
//! domains on one machine, as between two cell PCs: the producer in one, the daemon in the
//! other, the watcher back in the first. Both ends of the link are iceoryx2's own (its link
//! tunnel and Zenoh carrier); the test checks that jointwatch's services cross it whole, both
//! ways, and that a second tunnel in a domain is refused. Without the feature, the command says
//! how to get it.
//!
//! Run with: `cargo test --release --features zenoh --test it tunnel`

#[cfg(not(feature = "zenoh"))]
#[test]
fn without_the_feature_the_command_says_how_to_build_it() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_jointwatch"))
        .args(["bridge", "zenoh", "--robot", "r1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--features zenoh"), "{err}");
}

#[cfg(feature = "zenoh")]
mod zenoh_link {
    use std::time::Duration;

    use crossbeam::channel::Receiver;
    use jointwatch_util::child::ChildGuard;
    use serde_json::Value;

    use crate::live::free_tcp;
    use crate::pipeline::{
        Cell, assert_consecutive_event_seqs, finish, json_lines, kinds, wait_line,
    };

    /// Starts a tunnel in `cell` for robot r1 and waits until it has a Zenoh peer and bridges
    /// all of r1's services (pose, fault, status, verdict; data and wake-up each).
    fn tunnel(cell: &Cell, name: &str, endpoint: (&str, &str)) -> (ChildGuard, Receiver<String>) {
        let (g, rx) = cell.spawn_lines(
            name,
            &[
                "bridge",
                "zenoh",
                "--robot",
                "r1",
                endpoint.0,
                endpoint.1,
                "--no-multicast",
                "--json",
            ],
        );
        (g, rx)
    }

    fn wait_until_linked(rx: &Receiver<String>, name: &str) {
        let mut peer = false;
        let mut bridged = 0;
        let up = wait_line(rx, Duration::from_secs(60), |v| {
            peer |= v["type"] == "peer" && v["connected"] == true;
            bridged += usize::from(v["type"] == "bridged" && v["bridged"] == true);
            peer && bridged == 8
        });
        assert!(
            up.is_some(),
            "{name}: peer {peer}, {bridged} of 8 services bridged"
        );
    }

    fn summary(mut g: ChildGuard, rx: &Receiver<String>) -> Value {
        let status = g.stop(Duration::from_secs(10));
        assert!(
            status.is_some_and(|s| s.success()),
            "{}: {status:?}",
            g.name()
        );
        let lines = json_lines(rx, Duration::from_secs(2));
        lines
            .into_iter()
            .find(|v| v["type"] == "summary")
            .unwrap_or_else(|| panic!("{}: no summary", g.name()))
    }

    #[test]
    fn poses_cross_to_a_daemon_on_another_host_and_its_faults_come_back() {
        let (a, b) = (Cell::new("tunnel_a"), Cell::new("tunnel_b"));
        let endpoint = format!("tcp/127.0.0.1:{}", free_tcp());
        let (tunnel_a, rx_a) = tunnel(&a, "tunnel-a", ("--listen", &endpoint));
        let (tunnel_b, rx_b) = tunnel(&b, "tunnel-b", ("--connect", &endpoint));
        wait_until_linked(&rx_a, "tunnel-a");
        wait_until_linked(&rx_b, "tunnel-b");
        // A second tunnel in a domain would deliver every sample twice.
        let second = b
            .cmd(&["bridge", "zenoh", "--robot", "r1", "--no-multicast"])
            .stderr(std::process::Stdio::piped())
            .output()
            .unwrap();
        assert_eq!(second.status.code(), Some(2));
        let err = String::from_utf8_lossy(&second.stderr);
        assert!(err.contains("another bridge zenoh"), "{err}");

        // The daemon in B; its heartbeats reaching a watcher in A say both ways are open.
        let daemon = b.spawn("daemon", &["daemon", "--robot", "r1", "--json"]);
        let (mut watch, rx) = a.watch(&["--robot", "r1", "--json"]);
        assert!(
            wait_line(&rx, Duration::from_secs(60), |v| v["type"] == "status").is_some(),
            "no status of the daemon in B reached the watcher in A"
        );

        let mut producer = a.spawn(
            "producer",
            &[
                "produce",
                "emulate",
                "--robot",
                "r1",
                "--speed",
                "5",
                "--duration",
                "10",
                "--fault",
                "joint=2,deg=0.5,at=1.25,until=3.25",
            ],
        );
        assert!(
            producer
                .wait_timeout(Duration::from_secs(60))
                .is_some_and(|s| s.success()),
            "the producer in A ran and its final count was confirmed by the daemon in B"
        );
        let events: Vec<Value> = json_lines(&rx, Duration::from_secs(1))
            .into_iter()
            .filter(|v| v["type"] == "event")
            .collect();
        watch.stop(Duration::from_secs(1));
        assert_eq!(kinds(&events, "raised"), vec![2], "{events:?}");
        assert_eq!(kinds(&events, "cleared"), vec![2], "{events:?}");
        assert_consecutive_event_seqs(&events);

        let s = finish(daemon);
        let c = &s.robots[0].counters;
        // 10 s of emulated motion at 250 Hz.
        assert_eq!(c.samples_in, 2500, "{c:?}");
        assert_eq!(c.lost, 0, "{c:?}");

        for (g, rx) in [(tunnel_a, rx_a), (tunnel_b, rx_b)] {
            let name = g.name().to_string();
            let sum = summary(g, &rx);
            assert_eq!(sum["propagation_failures"], 0, "{name}: {sum}");
            assert_eq!(sum["discovery_failures"], 0, "{name}: {sum}");
        }
    }

    #[test]
    fn a_bad_or_taken_endpoint_is_an_error_that_names_it() {
        let cell = Cell::new("tunnel_bad");
        let run = |args: &[&str]| {
            let mut full = vec!["bridge", "zenoh", "--robot", "r1", "--no-multicast"];
            full.extend_from_slice(args);
            let out = cell
                .cmd(&full)
                .stderr(std::process::Stdio::piped())
                .output()
                .unwrap();
            assert_eq!(out.status.code(), Some(2), "{args:?}");
            // The error line (Zenoh logs its own warning before it).
            String::from_utf8_lossy(&out.stderr)
                .lines()
                .find(|l| l.starts_with("jointwatch: error:"))
                .unwrap_or_default()
                .to_string()
        };
        let err = run(&["--connect", "nowhere"]);
        assert!(err.contains("--connect nowhere: "), "{err}");
        let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let endpoint = format!("tcp/{}", taken.local_addr().unwrap());
        let err = run(&["--listen", &endpoint]);
        assert!(
            err.contains(&endpoint) && err.contains("in use") && !err.contains(".rs:"),
            "{err}"
        );
    }
}
