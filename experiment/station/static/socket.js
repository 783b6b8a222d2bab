// A WebSocket to the station that reconnects by itself. onMessage gets each parsed message; onState gets
// true/false when the connection comes and goes (and false when no message came for staleMs).
export function connect(path, onMessage, onState, staleMs = 1000) {
  const token = new URLSearchParams(location.search).get("token");
  const url = (location.protocol === "https:" ? "wss://" : "ws://") + location.host + path +
    (token ? "?token=" + encodeURIComponent(token) : "");
  let ws = null, last = 0, up = false, stopped = false;
  const set = (v) => { if (v !== up) { up = v; onState(v); } };
  function open() {
    ws = new WebSocket(url);
    ws.onmessage = (e) => { last = performance.now(); set(true); onMessage(JSON.parse(e.data)); };
    ws.onclose = () => { set(false); if (!stopped) setTimeout(open, 500); };
    ws.onerror = () => { try { ws.close(); } catch (err) { /* closing anyway */ } };
  }
  setInterval(() => { if (up && performance.now() - last > staleMs) set(false); }, 250);
  open();
  return {
    send(obj) { if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(obj)); },
    get up() { return up; },
    close() { stopped = true; if (ws) ws.close(); },
  };
}
