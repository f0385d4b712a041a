// Keys for the pages: while the service asks for one (401), a form takes it, and every later
// request of this tab carries it. The key is kept in sessionStorage: this tab only, gone
// when it closes, never in a cookie or a URL.
(() => {
  const STORE = "metarl-key";
  const plainFetch = window.fetch.bind(window);
  let asking = null;  // one form at a time; every refused request waits for it

  function withKey(init) {
    const key = sessionStorage.getItem(STORE);
    if (!key) return init || {};
    const headers = new Headers((init && init.headers) || {});
    headers.set("Authorization", `Bearer ${key}`);
    return {...(init || {}), headers};
  }

  function askForKey(message) {
    if (asking) return asking;
    asking = new Promise((resolve) => {
      const form = document.createElement("form");
      form.id = "key-form";
      form.style.cssText = "position:fixed;top:0;left:0;right:0;padding:12px;background:#fe9;" +
        "border-bottom:1px solid #ca6;z-index:10";
      form.innerHTML = `<label>${message} <input id="key-input" type="password" size="50"
        autocomplete="off"></label> <button type="submit">use this key</button>`;
      form.addEventListener("submit", (event) => {
        event.preventDefault();
        sessionStorage.setItem(STORE, form.querySelector("#key-input").value.trim());
        form.remove();
        asking = null;
        resolve();
      });
      document.body.prepend(form);
      form.querySelector("#key-input").focus();
    });
    return asking;
  }

  window.fetch = async (resource, init) => {
    let response = await plainFetch(resource, withKey(init));
    while (response.status === 401) {
      const had = sessionStorage.getItem(STORE);
      sessionStorage.removeItem(STORE);
      await askForKey(had ? "That key was refused; a valid key:" : "This service needs a key:");
      response = await plainFetch(resource, withKey(init));
    }
    return response;
  };

  // An <img> cannot send a header: with a key, its picture is fetched and shown as a blob.
  window.showImage = async (img, url) => {
    if (!sessionStorage.getItem(STORE)) { img.src = url; return; }
    const response = await window.fetch(url);
    if (response.ok) img.src = URL.createObjectURL(await response.blob());
  };

  // The same for downloads (CSV, plots, policies, reports): fetched with the key, then saved.
  document.addEventListener("click", async (event) => {
    const link = event.target.closest && event.target.closest("a[href]");
    if (!link || !sessionStorage.getItem(STORE)) return;
    const url = new URL(link.href, location.href);
    if (url.origin !== location.origin || url.pathname === "/" || url.pathname.startsWith("/ui/"))
      return;
    event.preventDefault();
    const response = await window.fetch(url);
    if (!response.ok) return;
    const saved = document.createElement("a");
    saved.href = URL.createObjectURL(await response.blob());
    saved.download = url.pathname.split("/").filter(Boolean).join("-");
    saved.click();
  });
})();
