// What a user's client does with a live exohal run, with Foxglove's own
// JavaScript client (@foxglove/ws-protocol, what Foxglove's and Lichtblick's
// players are built on): subscribe to every channel, watch, set parameters
// within and outside their range and read them back, mark a moment, call
// /arm and /stop. Shared by the Node test (node.mjs) and the page headless
// Chromium loads (page.html). Returns what it saw; the caller checks it.

const SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"];

function sleep(ms) {
  return new Promise((resolve) => setTimeout(resolve, ms));
}

function withTimeout(promise, ms, what) {
  return Promise.race([
    promise,
    sleep(ms).then(() => {
      throw new Error(`timed out after ${ms} ms waiting for ${what}`);
    }),
  ]);
}

// `options`: { FoxgloveClient, WebSocket, url, watchMs, decodeCheck(channel, json) }.
export async function exercise(options) {
  const { FoxgloveClient, WebSocket, url } = options;
  const watchMs = options.watchMs ?? 3000;
  const ws = new WebSocket(url, SUBPROTOCOLS);
  const client = new FoxgloveClient({ ws });
  const report = {
    protocol: null,
    serverInfo: null,
    channels: {},
    services: [],
    counts: {},
    problems: [],
    statuses: [],
    parameters: {},
    steps: [],
    calls: {},
    updates: [],
  };
  const channelsById = new Map();
  const channelsBySubscription = new Map();
  const servicesByName = new Map();
  const pendingCalls = new Map();
  const parameterWaiters = new Map();
  let callId = 1;
  let counting = false;

  const opened = new Promise((resolve, reject) => {
    client.on("open", resolve);
    client.on("error", (e) => reject(e));
  });
  const advertised = new Promise((resolve) => client.on("advertise", resolve));
  const servicesAdvertised = new Promise((resolve) =>
    client.on("advertiseServices", resolve),
  );
  client.on("serverInfo", (info) => {
    report.serverInfo = info;
  });
  client.on("status", (s) => report.statuses.push(s));
  client.on("advertise", (channels) => {
    for (const c of channels) {
      channelsById.set(c.id, c);
      report.channels[c.topic] = {
        schemaName: c.schemaName,
        schemaEncoding: c.schemaEncoding,
        schema: c.schema,
        encoding: c.encoding,
      };
      channelsBySubscription.set(client.subscribe(c.id), c);
    }
  });
  client.on("advertiseServices", (services) => {
    for (const s of services) {
      servicesByName.set(s.name, s);
      report.services.push(s.name);
    }
  });
  const decoder = new TextDecoder();
  client.on("message", ({ subscriptionId, data }) => {
    const channel = channelsBySubscription.get(subscriptionId);
    if (!channel) {
      report.problems.push(`message on unknown subscription ${subscriptionId}`);
      return;
    }
    let json;
    try {
      json = JSON.parse(decoder.decode(data));
    } catch (e) {
      report.problems.push(`${channel.topic}: not JSON: ${e}`);
      return;
    }
    if (options.decodeCheck) {
      const why = options.decodeCheck(channel, json);
      if (why) report.problems.push(`${channel.topic}: ${why}`);
    }
    if (counting) report.counts[channel.topic] = (report.counts[channel.topic] ?? 0) + 1;
  });
  client.on("parameterValues", ({ parameters, id }) => {
    for (const p of parameters) report.parameters[p.name] = p.value;
    const waiter = id !== undefined ? parameterWaiters.get(id) : undefined;
    if (waiter) {
      parameterWaiters.delete(id);
      waiter({ parameters, id });
    } else {
      // What the server publishes to every client subscribed to updates.
      report.updates.push(parameters);
    }
  });
  client.on("serviceCallResponse", (r) => {
    const pending = pendingCalls.get(r.callId);
    if (pending) {
      pendingCalls.delete(r.callId);
      pending.resolve(JSON.parse(decoder.decode(r.data)));
    }
  });
  client.on("serviceCallFailure", (f) => {
    const pending = pendingCalls.get(f.callId);
    if (pending) {
      pendingCalls.delete(f.callId);
      pending.resolve({ failure: f.message });
    }
  });

  await withTimeout(opened, 10000, "the connection");
  report.protocol = ws.protocol;
  await withTimeout(advertised, 10000, "the channels");
  await withTimeout(servicesAdvertised, 10000, "the services");

  // Watch for a while: every channel, counted.
  counting = true;
  const watchStart = Date.now();
  await sleep(watchMs);
  counting = false;
  report.watchedS = (Date.now() - watchStart) / 1000;

  const parameters = (names, id) => {
    const answer = new Promise((resolve) => parameterWaiters.set(id, resolve));
    client.getParameters(names, id);
    return withTimeout(answer, 5000, `getParameters ${id}`);
  };
  const set = async (params, id) => {
    const answer = new Promise((resolve) => parameterWaiters.set(id, resolve));
    client.setParameters(params, id);
    const { parameters: values } = await withTimeout(answer, 5000, `setParameters ${id}`);
    const read = await parameters(
      params.map((p) => p.name),
      `${id}-read`,
    );
    report.steps.push({ id, set: params, answer: values, readBack: read.parameters });
  };
  const call = (name, request) => {
    const service = servicesByName.get(name);
    if (!service) throw new Error(`no service ${name}: ${report.services.join(", ")}`);
    const id = callId++;
    const answer = new Promise((resolve) => pendingCalls.set(id, { resolve }));
    client.sendServiceCallRequest({
      serviceId: service.id,
      callId: id,
      encoding: "json",
      data: new TextEncoder().encode(JSON.stringify(request)),
    });
    return withTimeout(answer, 10000, `the ${name} call`).then((r) => {
      report.calls[name] = [...(report.calls[name] ?? []), r];
      return r;
    });
  };

  report.initial = (await parameters([], "all")).parameters;
  client.subscribeParameterUpdates(report.initial.map((p) => p.name));
  await set([{ name: "assist.gains.IS", value: 1.5 }], "within");
  await set([{ name: "assist.gains.IS", value: 5.0 }], "outside");
  await set([{ name: "assist.gains.LG", value: 2 }], "integer");
  await set([{ name: "run.mode", value: "turbo" }], "bad-mode");
  await set([{ name: "assist.gains.XX", value: 1.0 }], "unknown");
  await call("/mark", { label: "trial 1" });
  await call("/arm", {});
  // Give the run a step or two with the new gain before stopping it.
  await sleep(2500);
  // /stop latches zero assistance and the run goes on; once the stop's
  // tick has passed no fault is present, and /arm re-arms.
  await call("/stop", {});
  await sleep(1000);
  await call("/arm", {});
  await sleep(1000);
  client.close();
  return report;
}
