// A client that watches everything: `node watch.mjs ws://HOST:PORT SECONDS
// [stall]` subscribes to every channel a live exohal run advertises (the
// camera included) and counts what arrives, for the jitter benchmark
// (bench/live_jitter.sh). With `stall` it stops reading its socket after a
// second, as a frozen client would. Prints `MESSAGES CHANNELS`.
import wsProtocol from "@foxglove/ws-protocol";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;
const [url, seconds, stall] = [process.argv[2], Number(process.argv[3] ?? 10), process.argv[4] === "stall"];
const ws = new WebSocket(url, ["foxglove.sdk.v1", "foxglove.websocket.v1"]);
const client = new FoxgloveClient({ ws });
if (stall) ws.on("open", () => setTimeout(() => ws._socket.pause(), 1000));
let messages = 0;
let channels = 0;
client.on("advertise", (list) => {
  for (const c of list) {
    client.subscribe(c.id);
    channels += 1;
  }
});
client.on("message", () => (messages += 1));
client.on("error", (e) => {
  console.error(`watch: ${e}`);
  process.exit(1);
});
setTimeout(() => {
  console.log(`${messages} ${channels}`);
  client.close();
  process.exit(0);
}, seconds * 1000);
