// The link's token (after "#", which no request line carries) is traded for the page's
// cookie in a header, then taken out of the address bar and the history. A link opened in
// this same tab only changes the "#", so that is read too.
"use strict";
(function () {
  const why = document.getElementById("why");
  function unlock() {
    const token = decodeURIComponent(location.hash.replace(/^#(token=)?/, ""));
    history.replaceState(null, "", location.pathname + location.search);
    if (!token) return;
    why.textContent = "Checking the access link...";
    fetch("/session", { headers: { Authorization: "Bearer " + token }, cache: "no-store" })
      .then((r) => {
        if (r.ok) location.reload();
        else why.textContent = "That link's token is not this show's: open the link it printed.";
      })
      .catch(() => { why.textContent = "The show did not answer: is it running?"; });
  }
  window.addEventListener("hashchange", unlock);
  unlock();
})();
