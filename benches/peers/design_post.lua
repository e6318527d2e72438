-- wrk script: POST /api/design with examples/matched.json, every request distinct (plant.k_xi
-- moves by 1e-9 per request), so neither a cache nor anything else can serve a repeat.
local f = assert(io.open(os.getenv("FTSMC_DESIGN_BODY") or "examples/matched.json", "r"))
local template = f:read("*a")
f:close()
template = template:gsub('"k_xi"%s*:%s*[%d%.eE%+%-]+', '"k_xi": KXI', 1)
local counter = 0
wrk.method = "POST"
wrk.headers["Content-Type"] = "application/json"
request = function()
  counter = counter + 1
  local body = template:gsub("KXI", string.format("%.12f", 0.1 + 1e-9 * counter), 1)
  return wrk.format(nil, "/api/design", nil, body)
end
local non200 = 0
response = function(status, headers, body)
  if status ~= 200 then non200 = non200 + 1 end
end
done = function(summary, latency, requests)
  io.write(string.format("requests %d, errors(connect %d, read %d, write %d, timeout %d, status %d)\n",
    summary.requests, summary.errors.connect, summary.errors.read, summary.errors.write,
    summary.errors.timeout, summary.errors.status))
  io.write(string.format("throughput %.1f req/s; latency p50 %.1f ms, p90 %.1f ms, p99 %.1f ms, max %.1f ms\n",
    summary.requests / (summary.duration / 1e6), latency:percentile(50) / 1e3, latency:percentile(90) / 1e3,
    latency:percentile(99) / 1e3, latency.max / 1e3))
end
