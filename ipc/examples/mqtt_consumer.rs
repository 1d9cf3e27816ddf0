//! A minimal plant-side consumer of `jointwatch bridge mqtt`: subscribes to every cell's fault
//! events, status and bridge presence on the broker, prints them, tells a repeat (QoS 1 is at
//! least once) from a gap by each robot's `event_seq`, and reports what the bridge says it
//! dropped. The topics and payloads are in docs/mqtt.md (schema `jointwatch.mqtt.v1`); this
//! example depends only on rumqttc and serde_json, not on jointwatch.
//!
//! ```sh
//! cargo run -p jointwatch-ipc --example mqtt_consumer -- [HOST [PORT]]
//! ```

use std::collections::HashMap;
use std::time::Duration;

use rumqttc::{Client, Event, MqttOptions, Packet, QoS};
use serde_json::Value;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let host = args.next().unwrap_or_else(|| "127.0.0.1".into());
    let port: u16 = args.next().map_or(Ok(1883), |p| p.parse())?;

    // A persistent session (clean_session false) with a fixed id: events published while this
    // consumer is briefly away are kept for it by the broker.
    let mut options = MqttOptions::new("jointwatch-example-consumer", &host, port);
    options.set_clean_session(false);
    options.set_keep_alive(Duration::from_secs(10));
    let (client, mut connection) = Client::new(options, 64);
    client.subscribe("jointwatch/+/+/event", QoS::AtLeastOnce)?;
    client.subscribe("jointwatch/+/+/status", QoS::AtLeastOnce)?;
    client.subscribe("jointwatch/+/bridge", QoS::AtLeastOnce)?;
    println!("listening on mqtt://{host}:{port} for jointwatch/#");

    // Per (cell, robot): the next event sequence number expected.
    let mut next_seq: HashMap<(String, String), u64> = HashMap::new();
    for notification in connection.iter() {
        let publish = match notification {
            Ok(Event::Incoming(Packet::Publish(p))) => p,
            Ok(_) => continue,
            Err(e) => {
                // The iterator reconnects on the next call; wait a little first.
                eprintln!("broker: {e}; reconnecting");
                std::thread::sleep(Duration::from_secs(1));
                continue;
            }
        };
        let levels: Vec<&str> = publish.topic.split('/').collect();
        match levels.as_slice() {
            ["jointwatch", cell, "bridge"] => {
                let state = String::from_utf8_lossy(&publish.payload);
                println!("cell {cell}: bridge {state}");
            }
            ["jointwatch", cell, robot, what] => {
                let Ok(m) = serde_json::from_slice::<Value>(&publish.payload) else {
                    eprintln!("{}: not JSON", publish.topic);
                    continue;
                };
                if m["schema"] != "jointwatch.mqtt.v1" {
                    eprintln!("{}: unknown schema {}", publish.topic, m["schema"]);
                    continue;
                }
                match *what {
                    "event" => on_event(cell, robot, &m, &mut next_seq),
                    "status" => println!(
                        "{cell}/{robot}: status {} (joint {}), daemon {}, {} samples, {} lost",
                        m["state"], m["joint"], m["daemon"], m["samples_in"], m["lost"]
                    ),
                    _ => {}
                }
            }
            _ => {}
        }
    }
    Ok(())
}

fn on_event(cell: &str, robot: &str, m: &Value, next_seq: &mut HashMap<(String, String), u64>) {
    let key = (cell.to_string(), robot.to_string());
    if m["kind"] == "bridge_dropped" {
        println!(
            "{cell}/{robot}: the bridge dropped events {}..{} ({} events) while the broker was away",
            m["first_event_seq"], m["last_event_seq"], m["count"]
        );
        return;
    }
    let Some(seq) = m["event_seq"].as_u64() else {
        return;
    };
    // A daemon that starts again counts from 0 (its first event is `daemon_started`).
    let restarted = m["kind"] == "daemon_started";
    match next_seq.get(&key) {
        Some(&next) if seq < next && !restarted => return, // a repeat: already handled
        Some(&next) if seq > next => {
            println!("{cell}/{robot}: events {next}..{} missing", seq - 1)
        }
        _ => {}
    }
    next_seq.insert(key, seq + 1);
    match m["kind"].as_str() {
        Some("raised") => println!(
            "{cell}/{robot}: FAULT RAISED on joint {} ({} deg), event #{seq}",
            m["joint"], m["offset_deg"]
        ),
        Some("cleared") => println!(
            "{cell}/{robot}: fault on joint {} cleared, event #{seq}",
            m["joint"]
        ),
        Some(kind) => println!("{cell}/{robot}: {kind}, event #{seq}"),
        None => {}
    }
}
