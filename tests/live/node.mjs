// The Node test's client: `node node.mjs ws://127.0.0.1:PORT` exercises a
// live run (exercise.mjs), checks every message against the JSON Schema its
// channel advertised (Ajv) and the rates, and prints what it saw as JSON.
// Exits 1, saying why, when anything is off.
import wsProtocol from "@foxglove/ws-protocol";
import WebSocket from "ws";
import Ajv from "ajv";
import Ajv2020 from "ajv/dist/2020.js";
import { exercise } from "./exercise.mjs";

const { FoxgloveClient } = wsProtocol;

const url = process.argv[2];
const expectRateHz = Number(process.argv[3] ?? 100);
const validators = new Map();
const ajvs = {
  draft7: new Ajv({ strict: false, allErrors: true }),
  draft2020: new Ajv2020({ strict: false, allErrors: true }),
};
// schemars writes Rust's number formats; check them as what they say.
const integer = (lo, hi) => ({ type: "number", validate: (n) => Number.isInteger(n) && n >= lo && n <= hi });
const formats = {
  double: { type: "number", validate: Number.isFinite },
  float: { type: "number", validate: Number.isFinite },
  uint8: integer(0, 255),
  uint16: integer(0, 65535),
  uint32: integer(0, 2 ** 32 - 1),
  uint64: integer(0, Number.MAX_SAFE_INTEGER * 2048),
  uint: integer(0, Number.MAX_SAFE_INTEGER * 2048),
  int32: integer(-(2 ** 31), 2 ** 31 - 1),
  int64: integer(-Number.MAX_SAFE_INTEGER * 1024, Number.MAX_SAFE_INTEGER * 1024),
};
for (const ajv of Object.values(ajvs)) {
  for (const [name, format] of Object.entries(formats)) ajv.addFormat(name, format);
}
const schemaChecked = {};

const report = await exercise({
  FoxgloveClient,
  WebSocket,
  url,
  watchMs: 3000,
  decodeCheck(channel, json) {
    let validate = validators.get(channel.id);
    if (!validate) {
      const schema = JSON.parse(channel.schema);
      const ajv = String(schema.$schema ?? "").includes("2020-12") ? ajvs.draft2020 : ajvs.draft7;
      validate = ajv.compile(schema);
      validators.set(channel.id, validate);
    }
    schemaChecked[channel.topic] = (schemaChecked[channel.topic] ?? 0) + 1;
    if (!validate(json)) return `does not match ${channel.schemaName}: ${JSON.stringify(validate.errors)}`;
    return null;
  },
});
report.schemaChecked = schemaChecked;

const failures = [];
const check = (ok, why) => {
  if (!ok) failures.push(why);
};
check(report.protocol === "foxglove.sdk.v1", `subprotocol ${report.protocol}`);
check(report.problems.length === 0, `problems: ${report.problems.slice(0, 5).join("; ")}`);
const tickHz = (report.counts["/tick"] ?? 0) / report.watchedS;
check(Math.abs(tickHz - expectRateHz) < 0.25 * expectRateHz, `/tick at ${tickHz.toFixed(1)} Hz, expected ${expectRateHz}`);
const cameraHz = (report.counts["/camera"] ?? 0) / report.watchedS;
check(cameraHz > 2 && cameraHz < 8, `/camera at ${cameraHz.toFixed(1)} fps, expected about 5`);
for (const topic of ["/imu/left", "/imu/right", "/controller/left", "/controller/right", "/motor/left/command", "/classification"]) {
  check((report.counts[topic] ?? 0) > 0, `nothing on ${topic}`);
}
// The decision rule in force is shown, read-only.
const decision = report.initial?.find((p) => p.name === "assist.decision")?.value;
check(decision === "filter", `assist.decision shown as ${JSON.stringify(decision)}, expected "filter"`);
const step = (id) => report.steps.find((s) => s.id === id);
const value = (s, name) => s.readBack.find((p) => p.name === name)?.value;
check(value(step("within"), "assist.gains.IS") === 1.5, `IS read back ${JSON.stringify(step("within"))}`);
check(value(step("outside"), "assist.gains.IS") === 1.5, `IS after 5.0: ${JSON.stringify(step("outside"))}`);
check(value(step("integer"), "assist.gains.LG") === 2, `LG after 2: ${JSON.stringify(step("integer"))}`);
check(value(step("bad-mode"), "run.mode") === "vision-on", `mode after turbo: ${JSON.stringify(step("bad-mode"))}`);
check(
  report.updates.some((ps) => ps.some((p) => p.name === "assist.gains.IS" && p.value === 1.5)),
  `no update published to subscribers: ${JSON.stringify(report.updates)}`,
);
const errors = report.statuses.filter((s) => s.level === 2).map((s) => s.message);
check(errors.some((m) => m.includes("assist.gains.IS") && m.includes("[0, 2]")), `no range error: ${JSON.stringify(errors)}`);
check(errors.some((m) => m.includes("run.mode")), `no mode error: ${JSON.stringify(errors)}`);
check(errors.some((m) => m.includes("no such parameter")), `no unknown-name error: ${JSON.stringify(errors)}`);
const [arm1, arm2] = report.calls["/arm"] ?? [];
check(arm1?.accepted === true, `/arm while active: ${JSON.stringify(arm1)}`);
check(report.calls["/stop"]?.[0]?.accepted === true, `/stop: ${JSON.stringify(report.calls["/stop"])}`);
check(arm2?.accepted === true, `/arm after /stop re-arms: ${JSON.stringify(arm2)}`);
check(report.calls["/mark"]?.[0]?.accepted === true, `/mark: ${JSON.stringify(report.calls["/mark"])}`);
check(report.services.sort().join(",") === "/arm,/mark,/stop", `services ${report.services}`);

console.log(JSON.stringify(report));
if (failures.length > 0) {
  console.error(`FAILED:\n- ${failures.join("\n- ")}`);
  process.exit(1);
}
