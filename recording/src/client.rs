//! A minimal `foxglove.sdk.v1` WebSocket subscriber (feature `client`): connects, subscribes to
//! the wanted topics as the server advertises them, and hands back each message's topic, log
//! time and payload. What the live-view tests use in place of the Foxglove app.

use anyhow::{anyhow, bail, Context as _, Result};
use std::collections::HashMap;
use std::net::TcpStream;
use std::time::Duration;
use tungstenite::client::IntoClientRequest;
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

/// One message received on a subscribed topic.
#[derive(Clone, Debug)]
pub struct Received {
    /// The channel's topic.
    pub topic: String,
    /// The message's log time (ns since the epoch).
    pub log_time: u64,
    /// The encoded message (protobuf or JSON, as the channel advertised).
    pub payload: Vec<u8>,
}

/// A subscriber to some topics of one live server.
pub struct LiveClient {
    ws: WebSocket<MaybeTlsStream<TcpStream>>,
    wanted: Vec<String>,
    /// Subscription id → topic.
    subscribed: HashMap<u32, String>,
    /// Subscription id → the server's channel id.
    channels: HashMap<u32, u64>,
    next_id: u32,
}

impl LiveClient {
    /// Connect to `url` (`ws://host:port`) and subscribe to `topics` once they are advertised.
    /// Reads wait at most `poll` for a frame.
    pub fn connect(url: &str, topics: &[&str], poll: Duration) -> Result<Self> {
        let mut request = url.into_client_request().with_context(|| format!("live URL {url}"))?;
        request
            .headers_mut()
            .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse()?);
        let (mut ws, _) = tungstenite::connect(request).with_context(|| format!("connect to {url}"))?;
        if let MaybeTlsStream::Plain(s) = ws.get_mut() {
            s.set_read_timeout(Some(poll))?;
        }
        Ok(Self {
            ws,
            wanted: topics.iter().map(|t| t.to_string()).collect(),
            subscribed: HashMap::new(),
            channels: HashMap::new(),
            next_id: 1,
        })
    }

    /// Topics subscribed so far.
    pub fn subscribed(&self) -> impl Iterator<Item = &str> {
        self.subscribed.values().map(String::as_str)
    }

    /// The next message on a subscribed topic, or `None` when nothing arrived within the poll
    /// time. Advertisements are answered with subscriptions on the way.
    pub fn receive(&mut self) -> Result<Option<Received>> {
        loop {
            let msg = match self.ws.read() {
                Ok(m) => m,
                Err(tungstenite::Error::Io(e))
                    if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) =>
                {
                    return Ok(None)
                }
                Err(e) => bail!("live connection: {e}"),
            };
            match msg {
                Message::Text(text) => self.advertised(&text)?,
                Message::Binary(data) => return self.message(&data).map(Some),
                Message::Close(_) => bail!("the live server closed the connection"),
                _ => {}
            }
        }
    }

    fn advertised(&mut self, text: &str) -> Result<()> {
        let v: serde_json::Value = serde_json::from_str(text).context("live server: a text frame that is not JSON")?;
        if v["op"] == "status" {
            return self.status(&v);
        }
        if v["op"] != "advertise" {
            return Ok(());
        }
        let channels = v["channels"]
            .as_array()
            .ok_or_else(|| anyhow!("advertise without channels"))?;
        for c in channels {
            let topic = c["topic"].as_str().unwrap_or_default();
            if !self.wanted.iter().any(|t| t == topic) || self.subscribed.values().any(|t| t == topic) {
                continue;
            }
            let Some(channel) = c["id"].as_u64() else {
                bail!("advertise: channel {topic} without an id");
            };
            self.subscribe(channel, topic.to_string())?;
        }
        Ok(())
    }

    fn subscribe(&mut self, channel: u64, topic: String) -> Result<()> {
        let sub = serde_json::json!({"op": "subscribe", "subscriptions": [{"id": self.next_id, "channelId": channel}]});
        self.ws.send(Message::text(sub.to_string()))?;
        self.subscribed.insert(self.next_id, topic);
        self.channels.insert(self.next_id, channel);
        self.next_id += 1;
        Ok(())
    }

    /// The foxglove 0.30 server sends a channel's advertisement before it files the channel
    /// under the client (`advertise_channels`), so a subscription that answers at once can be
    /// refused as "Unknown channel ID"; by the time that status arrives the channel is filed,
    /// and subscribing again succeeds. Other statuses are ignored.
    fn status(&mut self, v: &serde_json::Value) -> Result<()> {
        let message = v["message"].as_str().unwrap_or_default();
        let Some(channel) = message
            .strip_prefix("Unknown channel ID: ")
            .and_then(|n| n.trim().parse::<u64>().ok())
        else {
            return Ok(());
        };
        let refused: Vec<u32> = self
            .channels
            .iter()
            .filter(|&(_, &c)| c == channel)
            .map(|(&id, _)| id)
            .collect();
        for id in refused {
            self.channels.remove(&id);
            if let Some(topic) = self.subscribed.remove(&id) {
                self.subscribe(channel, topic)?;
            }
        }
        Ok(())
    }

    /// A binary frame: opcode 1 (message data), subscription id, log time, payload.
    fn message(&self, data: &[u8]) -> Result<Received> {
        if data.len() < 13 || data[0] != 1 {
            bail!(
                "live server: a binary frame that is not message data ({} bytes)",
                data.len()
            );
        }
        let id = u32::from_le_bytes(data[1..5].try_into()?);
        let log_time = u64::from_le_bytes(data[5..13].try_into()?);
        let topic = self
            .subscribed
            .get(&id)
            .ok_or_else(|| anyhow!("live server: message for unknown subscription {id}"))?;
        Ok(Received {
            topic: topic.clone(),
            log_time,
            payload: data[13..].to_vec(),
        })
    }
}
