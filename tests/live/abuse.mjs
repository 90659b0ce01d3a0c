// A client that misbehaves: `node abuse.mjs ws://HOST:PORT` sends garbage
// text and binary frames, floods setParameters with values out of range,
// calls services with garbage and disconnects in the middle of an /arm
// call; a second client then checks the server still answers and the
// parameters kept their values. Prints what it did as JSON; exits 1 when
// the server stopped answering or a parameter changed.
import wsProtocol from "@foxglove/ws-protocol";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;
const url = process.argv[2];
const protocols = ["foxglove.sdk.v1", "foxglove.websocket.v1"];
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
const report = { garbage: 0, flood: 0, services: 0, told: 0, closed_by_server: false };

// Raw garbage on a socket of its own.
const raw = new WebSocket(url, protocols);
await new Promise((resolve, reject) => {
  raw.on("open", resolve);
  raw.on("error", reject);
});
for (let i = 0; i < 200; i++) {
  raw.send(i % 2 ? `{"op": "setParameters", "parameters": [{"name": ${"[".repeat(i)}` : Buffer.from([2, i, 255, 0, 7]));
  report.garbage += 1;
}
raw.send(JSON.stringify({ op: "subscribe", subscriptions: [{ id: 1, channelId: 99999 }] }));
raw.send(JSON.stringify({ op: "advertise", channels: [{ id: 1, topic: "/motor/left/command", encoding: "json", schemaName: "x" }] }));
raw.close();

// A flood of refused values and bad service calls, then a call cut off.
const client = new FoxgloveClient({ ws: new WebSocket(url, protocols) });
const services = new Promise((resolve) => client.on("advertiseServices", resolve));
// Refusals past 10 a second are not answered one by one (answering each
// would fill this client's queue and get it disconnected).
client.on("status", () => (report.told += 1));
let closing = false;
client.on("close", () => (report.closed_by_server = !closing));
await new Promise((resolve) => client.on("open", resolve));
const byName = new Map((await services).map((s) => [s.name, s]));
for (let i = 0; i < 2000; i++) {
  client.setParameters([{ name: "assist.gains.IS", value: 100 + i }, { name: "run.mode", value: i }]);
  report.flood += 1;
}
// The flood's refusals fill the operator's queue (the run records a few a
// tick); let it drain so that the garbage calls below are recorded too.
await sleep(2000);
// Twenty parameters in one request: the first 16 are taken, the rest
// refused, and the client is told.
client.setParameters(Array.from({ length: 20 }, () => ({ name: "assist.gains.IS", value: 100 })));
for (const [i, name] of ["/arm", "/stop", "/mark", "/mark"].entries()) {
  client.sendServiceCallRequest({
    serviceId: byName.get(name).id,
    callId: 100 + i,
    encoding: i === 3 ? "cbor" : "json",
    data: new TextEncoder().encode(i === 2 ? '{"label": 3}' : "garbage{"),
  });
  report.services += 1;
}
client.sendServiceCallRequest({ serviceId: byName.get("/arm").id, callId: 999, encoding: "json", data: new TextEncoder().encode("{}") });
closing = true;
client.close();

// A well-behaved client afterwards: the server answers, nothing changed.
await sleep(500);
const check = new FoxgloveClient({ ws: new WebSocket(url, protocols) });
await new Promise((resolve) => check.on("open", resolve));
const values = new Promise((resolve) => check.on("parameterValues", resolve));
check.getParameters([], "after");
const { parameters } = await Promise.race([values, sleep(5000).then(() => ({ parameters: null }))]);
check.close();
report.after = parameters;
console.log(JSON.stringify(report));
const is = parameters?.find((p) => p.name === "assist.gains.IS")?.value;
const mode = parameters?.find((p) => p.name === "run.mode")?.value;
if (report.closed_by_server) {
  console.error("FAILED: the server disconnected the flooding client");
  process.exit(1);
}
if (is !== 1.4 || mode !== "vision-on") {
  console.error(`FAILED: after the abuse IS = ${is}, run.mode = ${mode} (expected 1.4 and vision-on)`);
  process.exit(1);
}
