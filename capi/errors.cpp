// SPDX-License-Identifier: Apache-2.0
// Status codes, the thread-local error message and the library version.
#include <fmt/format.h>

#include "capi_internal.h"

namespace langsvr::capi {

namespace {
thread_local std::string t_last_error;
}

void clear_error() { t_last_error.clear(); }

langsvr_status fail(langsvr_status status, const std::string& message, const langsvr_context* context) {
    try {
        t_last_error = message;
    } catch (...) {
        // Out of memory while recording the message: keep the status, lose the text.
    }
    if (context && context->log_fn) context->log_fn(context->log_payload, LANGSVR_LOG_ERROR, t_last_error.c_str());
    return status;
}

langsvr_status status_of(Status s) {
    switch (s) {
        case Status::ok: return LANGSVR_OK;
        case Status::invalid_argument: return LANGSVR_ERROR_INVALID_ARGUMENT;
        case Status::io_error: return LANGSVR_ERROR_IO;
        case Status::format_error: return LANGSVR_ERROR_FORMAT;
        case Status::unsupported: return LANGSVR_ERROR_UNSUPPORTED;
        case Status::out_of_memory: return LANGSVR_ERROR_OUT_OF_MEMORY;
        case Status::cancelled: return LANGSVR_ERROR_CANCELLED;
        case Status::internal: return LANGSVR_ERROR_INTERNAL;
        case Status::version_mismatch: return LANGSVR_ERROR_VERSION;
        case Status::not_found: return LANGSVR_ERROR_NOT_FOUND;
    }
    return LANGSVR_ERROR;
}

langsvr_status handle_exception(const char* function, const langsvr_context* context) {
    try {
        throw;
    } catch (const Error& e) {
        return fail(status_of(e.status()), e.what(), context);
    } catch (const std::bad_alloc&) {
        return fail(LANGSVR_ERROR_OUT_OF_MEMORY, std::string(function) + ": out of memory", context);
    } catch (const std::exception& e) {
        return fail(LANGSVR_ERROR, std::string(function) + ": " + e.what(), context);
    } catch (...) {
        return fail(LANGSVR_ERROR, std::string(function) + ": unknown error", context);
    }
}

}  // namespace langsvr::capi

extern "C" {

LANGSVR_API const char* langsvr_last_error(void) { return langsvr::capi::t_last_error.c_str(); }

LANGSVR_API const char* langsvr_status_string(langsvr_status status) {
    switch (status) {
        case LANGSVR_OK: return "LANGSVR_OK";
        case LANGSVR_ERROR: return "LANGSVR_ERROR";
        case LANGSVR_ERROR_INVALID_ARGUMENT: return "LANGSVR_ERROR_INVALID_ARGUMENT";
        case LANGSVR_ERROR_OUT_OF_MEMORY: return "LANGSVR_ERROR_OUT_OF_MEMORY";
        case LANGSVR_ERROR_NOT_FOUND: return "LANGSVR_ERROR_NOT_FOUND";
        case LANGSVR_ERROR_UNSUPPORTED: return "LANGSVR_ERROR_UNSUPPORTED";
        case LANGSVR_ERROR_VERSION: return "LANGSVR_ERROR_VERSION";
        case LANGSVR_ERROR_IO: return "LANGSVR_ERROR_IO";
        case LANGSVR_ERROR_FORMAT: return "LANGSVR_ERROR_FORMAT";
        case LANGSVR_ERROR_CANCELLED: return "LANGSVR_ERROR_CANCELLED";
        case LANGSVR_ERROR_INTERNAL: return "LANGSVR_ERROR_INTERNAL";
        default: return "LANGSVR_UNKNOWN_STATUS";
    }
}

LANGSVR_API uint32_t langsvr_version(void) { return LANGSVR_VERSION_NUMBER; }
LANGSVR_API const char* langsvr_version_string(void) { return LANGSVR_VERSION_STRING; }

}  // extern "C"
