// Two clients that fall behind a live run: `node slow.mjs ws://HOST:PORT RESUME_S`.
//
// - The first subscribes to every channel, reads for a second, stops
//   reading its socket until RESUME_S seconds after it connected, then
//   reads again until the server closes the connection at the run's end.
// - The second connects once the first has a message, subscribes to every
//   channel, reads for a second and then never reads again: the run must
//   end without waiting for it.
//
// When the first is closed, prints as JSON what it received and what it
// can prove it missed (every /tick and /controller/left|right message
// carries its tick's time, 10 ms apart at 100 Hz: a gap is that many
// messages the server never sent it), then stays alive, the second still
// stalled, until killed.
import wsProtocol from "@foxglove/ws-protocol";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;
const [url, resumeS] = [process.argv[2], Number(process.argv[3] ?? 12)];
const PERIOD_NS = 10_000_000n;

function watch(name, { onFirstMessage } = {}) {
  const ws = new WebSocket(url, ["foxglove.sdk.v1", "foxglove.websocket.v1"]);
  const client = new FoxgloveClient({ ws });
  const topics = new Map();
  const report = { name, total: 0, received: {}, missed: {}, statuses: [] };
  const lastTime = {};
  client.on("advertise", (list) => {
    for (const c of list) topics.set(client.subscribe(c.id), c.topic);
  });
  client.on("message", ({ subscriptionId, data }) => {
    const topic = topics.get(subscriptionId);
    if (report.total === 0) onFirstMessage?.();
    report.total += 1;
    report.received[topic] = (report.received[topic] ?? 0) + 1;
    if (topic === "/tick" || topic.startsWith("/controller/")) {
      const t = BigInt(JSON.parse(new TextDecoder().decode(data)).t_ns);
      if (lastTime[topic] !== undefined) {
        const gap = (t - lastTime[topic]) / PERIOD_NS - 1n;
        if (gap < 0n) report.statuses.push(`${topic} went back in time`);
        report.missed[topic] = (report.missed[topic] ?? 0) + Number(gap);
      }
      lastTime[topic] = t;
    }
  });
  client.on("status", (s) => report.statuses.push(s.message));
  client.on("error", (e) => report.statuses.push(`error: ${e}`));
  return { ws, client, report };
}

const stalled = [];
const first = watch("behind", {
  onFirstMessage() {
    const second = watch("stalled");
    second.ws.on("open", () => setTimeout(() => second.ws._socket.pause(), 1000));
    stalled.push(second);
  },
});
first.ws.on("open", () => {
  setTimeout(() => first.ws._socket.pause(), 1000);
  setTimeout(() => first.ws._socket.resume(), resumeS * 1000);
});
first.client.on("close", () => {
  console.log(JSON.stringify(first.report));
  // Keep the second client stalled until the test has seen the run end.
  setInterval(() => {}, 1000);
});
