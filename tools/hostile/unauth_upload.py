"""Peak memory of `pdwlab serve` under one unauthenticated 500 MB upload.

    python3 tools/hostile/unauth_upload.py target/release/pdwlab 8761

Starts a server on a fresh data directory, sends a checkpoint PUT without a
token over a raw socket, and prints the answer, how long it took and the
server's peak RSS (VmHWM) before and after. Linux only (/proc).
"""
import socket, sys, time, subprocess, os, re
binary, port = sys.argv[1], int(sys.argv[2])
d = f"/tmp/pdwlab-unauth-{port}"; subprocess.run(["rm","-rf",d])
p = subprocess.Popen([binary,"serve","--data",d,"--bind",f"127.0.0.1:{port}"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
time.sleep(1.5)
hwm = lambda: int(re.search(r"VmHWM:\s+(\d+)", open(f"/proc/{p.pid}/status").read()).group(1))//1024
before = hwm()
n = 500 << 20
s = socket.create_connection(("127.0.0.1", port))
s.sendall(f"PUT /api/worker/runs/1/checkpoint?update=1 HTTP/1.1\r\nHost: x\r\nContent-Length: {n}\r\n\r\n".encode())
chunk = b"\0" * (1 << 20); t = time.time()
try:
    for _ in range(n >> 20): s.sendall(chunk)
except OSError as e: pass
s.settimeout(30)
try: ans = s.recv(200).decode(errors="replace").split("\r\n")[0]
except OSError as e: ans = str(e)
print(f"{binary}: answer {ans!r} after {time.time()-t:.2f} s; peak RSS {before} MB -> {hwm()} MB")
p.terminate()
