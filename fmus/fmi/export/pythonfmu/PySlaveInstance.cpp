
#include "fmu_except.hpp"

#include "pythonfmu/Logger.hpp"
#include "pythonfmu/PyState.hpp"
#include "pythonfmu/SlaveInstance.hpp"

#include <filesystem>
#include <cstdlib>
#include <fstream>
#include <functional>
#include <mutex>
#include <sstream>
#include <string>
#include <utility>

using namespace pythonfmu;

namespace
{
std::string getline(const std::filesystem::path& fileName)
{
    std::string line;
    std::ifstream infile(fileName);
    std::getline(infile, line);
    return line;
}

// flexrobot: find the slave class in the module's own namespace instead of executing the script again.
// Upstream imported the module, then executed its source a second time (globals: the module's dict,
// locals: a fresh dict) only to list the classes it defines, and at every instantiation:
// - each execution created a new copy of every class in the script, and the MRO list made from it
//   (PySequence_List) was never released, so every instantiation kept one more slave class alive
//   with its methods and MRO (~20-40 KB per instantiate/free cycle of a flexrobot plant FMU);
// - the repr strings and UTF-8 bytes of every MRO entry and of the class name were never released;
// - the module's dict, a borrowed reference (PyModule_GetDict), was released once per call (a
//   generated script adds one reference per execution to survive it: _PYTHONFMU_GLOBALS_REFS).
// The module's dict holds the same top-level names, in the same order, as that second execution's
// locals did, and the class returned was the module's own attribute of that name, so the choice is
// unchanged: the entry whose __mro__ has Fmi2Slave deepest (first one on ties).
PyObject* findClass(const std::string& /*resources*/, const std::string& moduleName)
{
    PyObject* pyModule = PyImport_ImportModule(moduleName.c_str());
    if (pyModule == nullptr) {
        return nullptr;
    }
    PyObject* pGlobals = PyModule_GetDict(pyModule); // borrowed
    PyObject* pyClass = nullptr;
    Py_ssize_t deepestChain = 0;
    PyObject *key, *value;
    Py_ssize_t pos = 0;

    while (PyDict_Next(pGlobals, &pos, &key, &value)) {
        if (!PyType_Check(value)) {
            continue;
        }
        PyObject* pMro = PyObject_GetAttrString(value, "__mro__");
        if (pMro == nullptr || !PyTuple_Check(pMro)) {
            Py_XDECREF(pMro);
            PyErr_Clear();
            continue;
        }
        const Py_ssize_t n = PyTuple_Size(pMro);
        for (Py_ssize_t i = deepestChain + 1; i < n; ++i) {
            PyObject* pName = PyObject_GetAttrString(PyTuple_GetItem(pMro, i), "__name__");
            const bool isSlave = pName != nullptr && PyUnicode_Check(pName) &&
                PyUnicode_CompareWithASCIIString(pName, "Fmi2Slave") == 0;
            Py_XDECREF(pName);
            PyErr_Clear();
            if (isSlave) {
                pyClass = value;
                deepestChain = i;
                break;
            }
        }
        Py_DECREF(pMro);
    }

    if (pyClass == nullptr) {
        PyErr_Format(PyExc_ImportError, "module '%s' defines no subclass of Fmi2Slave", moduleName.c_str());
    } else {
        Py_INCREF(pyClass);
    }
    Py_DECREF(pyModule);
    return pyClass;
}

void py_safe_run(const std::function<void(PyGILState_STATE gilState)>& f)
{
    PyGILState_STATE gil_state = PyGILState_Ensure();
    f(gil_state);
    PyGILState_Release(gil_state);
}

} // namespace

class PySlaveInstance : public SlaveInstance
{
public:
    explicit PySlaveInstance(fmu_data data)
        : data_(std::move(data))
    {
        py_safe_run([this](PyGILState_STATE gilState) {
            // Append resources path to python sys path
            PyObject* sys_module = PyImport_ImportModule("sys");
            if (sys_module == nullptr) {
                handle_py_exception("[ctor] PyImport_ImportModule", gilState);
            }
            PyObject* sys_path = PyObject_GetAttrString(sys_module, "path");
            Py_DECREF(sys_module);
            if (sys_path == nullptr) {
                handle_py_exception("[ctor] PyObject_GetAttrString", gilState);
            }
            // flexrobot: once per folder, and release the string (upstream inserted the folder again at
            // every instantiation and leaked the string: sys.path grew by one entry per cycle)
            PyObject* resources = PyUnicode_FromString(resourceLocation().c_str());
            int success = resources == nullptr ? -1 : PySequence_Contains(sys_path, resources);
            if (success == 0) {
                success = PyList_Insert(sys_path, 0, resources);
            } else if (success == 1) {
                success = 0;
            }
            Py_XDECREF(resources);
            Py_DECREF(sys_path);
            if (success != 0) {
                handle_py_exception("[ctor] PyList_Insert", gilState);
            }

            std::string moduleName = getline(resourceLocation() + "/slavemodule.txt");

            pClass_ = findClass(resourceLocation(), moduleName);
            if (pClass_ == nullptr) {
                handle_py_exception("[ctor] findClass", gilState);
            }

            initialize(gilState);
        });
    }

    void clearLogBuffer() const
    {
        clearLogStrBuffer();

        // flexrobot: the field names are made once per instance (names_), and an empty queue, the
        // usual case, costs one size test (upstream built three strings at every FMI call)
        if (pMessages_ != nullptr && PyList_Check(pMessages_) && PyList_Size(pMessages_) > 0) {
            PyObject* msgField = names_.msg;
            PyObject* categoryField = names_.category;
            PyObject* statusField = names_.status;
            const auto size = PyList_Size(pMessages_);
            for (auto i = 0; i < size; i++) {
                PyObject* msg = PyList_GetItem(pMessages_, i);

                const auto msgAttr = PyObject_GetAttr(msg, msgField);
                const auto categoryAttr = PyObject_GetAttr(msg, categoryField);
                const auto statusAttr = PyObject_GetAttr(msg, statusField);

                const auto statusValue = static_cast<fmi2Status>(PyLong_AsLong(statusAttr));

                PyObject* msgValue = PyUnicode_AsEncodedString(msgAttr, "utf-8", nullptr);
                char* msgStr = PyBytes_AsString(msgValue);
                logStrBuffer.emplace_back(msgValue);

                const char* categoryStr = "";
                if (categoryAttr != Py_None) {
                    PyObject* categoryValue = PyUnicode_AsEncodedString(categoryAttr, "utf-8", nullptr);
                    categoryStr = PyBytes_AsString(categoryValue);
                    logStrBuffer.emplace_back(categoryValue);
                }


                log(statusValue, categoryStr, msgStr);
                // flexrobot: PyObject_GetAttr returns new references (upstream leaked three per message)
                Py_XDECREF(msgAttr);
                Py_XDECREF(categoryAttr);
                Py_XDECREF(statusAttr);
            }
            PyList_SetSlice(pMessages_, 0, size, nullptr);
        }
    }

    void initialize(PyGILState_STATE gilState)
    {
        Py_XDECREF(pInstance_);
        Py_XDECREF(pMessages_);

        PyObject* args = PyTuple_New(0);
        PyObject* kwargs = Py_BuildValue("{ss,ss,sn,si}",
            "instance_name", data_.instanceName.c_str(),
            "resources", data_.resourceLocation.c_str(),
            "logger", data_.fmiLogger,
            "visible", data_.visible);
        pInstance_ = PyObject_Call(pClass_, args, kwargs);
        Py_DECREF(args);
        Py_DECREF(kwargs);
        if (pInstance_ == nullptr) {
            handle_py_exception("[initialize] PyObject_Call", gilState);
        }
        pMessages_ = PyObject_CallMethod(pInstance_, "_get_log_queue", nullptr);
        names_.make();
        if (!names_.ok()) {
            handle_py_exception("[initialize] PyUnicode_InternFromString", gilState);
        }
    }

    void SetupExperiment(double startTime, std::optional<double> stop, std::optional<double> tolerance) override
    {
        py_safe_run([this, startTime, stop, tolerance](PyGILState_STATE gilState) {
            PyObject* pyStop = stop ? Py_BuildValue("d", *stop) : (Py_INCREF(Py_None), Py_None);
            PyObject* pyTol = tolerance ? Py_BuildValue("d", *tolerance) : (Py_INCREF(Py_None), Py_None);

            auto f = PyObject_CallMethod(pInstance_, "setup_experiment", "(dOO)", startTime, pyStop, pyTol);

            Py_DECREF(pyStop);
            Py_DECREF(pyTol);

            if (f == nullptr) {
                handle_py_exception("[setupExperiment] PyObject_CallMethod", gilState);
            }
            Py_DECREF(f);
            clearLogBuffer();
        });
    }

    void EnterInitializationMode() override
    {
        py_safe_run([this](PyGILState_STATE gilState) {
            auto f = PyObject_CallMethod(pInstance_, "enter_initialization_mode", nullptr);
            if (f == nullptr) {
                handle_py_exception("[enterInitializationMode] PyObject_CallMethod", gilState);
            }
            Py_DECREF(f);
            clearLogBuffer();
        });
    }

    void ExitInitializationMode() override
    {
        py_safe_run([this](PyGILState_STATE gilState) {
            auto f = PyObject_CallMethod(pInstance_, "exit_initialization_mode", nullptr);
            if (f == nullptr) {
                handle_py_exception("[exitInitializationMode] PyObject_CallMethod", gilState);
            }
            Py_DECREF(f);
            clearLogBuffer();
        });
    }

    bool Step(double currentTime, double stepSize) override
    {
        bool status;
        py_safe_run([this, &status, currentTime, stepSize](PyGILState_STATE gilState) {
            // flexrobot: the method by its interned name, the arguments made directly (upstream parsed
            // a format string and looked the name up by a new string at every call)
            PyObject* pyT = PyFloat_FromDouble(currentTime);
            PyObject* pyH = PyFloat_FromDouble(stepSize);
            PyObject* f = (pyT != nullptr && pyH != nullptr)
                ? PyObject_CallMethodObjArgs(pInstance_, names_.do_step, pyT, pyH, nullptr) : nullptr;
            Py_XDECREF(pyT);
            Py_XDECREF(pyH);
            if (f == nullptr) {
                handle_py_exception("[doStep] PyObject_CallMethod", gilState);
            }
            status = static_cast<bool>(PyObject_IsTrue(f));
            Py_DECREF(f);
            clearLogBuffer();
        });

        return status;
    }

    void Reset() override
    {
        py_safe_run([this](PyGILState_STATE gilState) {
            initialize(gilState);
        });
    }

    void Terminate() override
    {
        py_safe_run([this](PyGILState_STATE gilState) {
            auto f = PyObject_CallMethod(pInstance_, "terminate", nullptr);
            if (f == nullptr) {
                handle_py_exception("[terminate] PyObject_CallMethod", gilState);
            }
            Py_DECREF(f);
            clearLogBuffer();
        });
    }

    void SetReal(const fmi2ValueReference* vr, std::size_t nvr, const fmi2Real* values) override
    {
        py_safe_run([this, &vr, nvr, &values](PyGILState_STATE gilState) {
            // flexrobot: PyLong/PyFloat made directly and the method by its interned name (Py_BuildValue
            // and PyObject_CallMethod parse a format string per value and per call); value
            // references as unsigned (fmi2ValueReference), where "i" wrapped those above 2^31 - 1
            PyObject* vrs = valueReferences(vr, nvr);
            PyObject* refs = vrs != nullptr ? PyList_New(nvr) : nullptr;
            for (std::size_t i = 0; refs != nullptr && i < nvr; i++) {
                PyObject* v = PyFloat_FromDouble(values[i]);
                if (v == nullptr || PyList_SetItem(refs, i, v) != 0) {
                    Py_CLEAR(refs);
                }
            }
            PyObject* f = refs != nullptr ? PyObject_CallMethodObjArgs(pInstance_, names_.set_real, vrs, refs, nullptr) : nullptr;
            Py_XDECREF(vrs);
            Py_XDECREF(refs);
            if (f == nullptr) {
                handle_py_exception("[setReal] PyObject_CallMethod", gilState);
            }
            Py_DECREF(f);
            clearLogBuffer();
        });
    }

    void SetInteger(const fmi2ValueReference* vr, std::size_t nvr, const fmi2Integer* values) override
    {
        py_safe_run([this, &vr, nvr, &values](PyGILState_STATE gilState) {
            PyObject* vrs = PyList_New(nvr);
            PyObject* refs = PyList_New(nvr);
            for (int i = 0; i < nvr; i++) {
                PyList_SetItem(vrs, i, Py_BuildValue("i", vr[i]));
                PyList_SetItem(refs, i, Py_BuildValue("i", values[i]));
            }

            auto f = PyObject_CallMethod(pInstance_, "set_integer", "(OO)", vrs, refs);
            Py_DECREF(vrs);
            Py_DECREF(refs);
            if (f == nullptr) {
                handle_py_exception("[setInteger] PyObject_CallMethod", gilState);
            }
            Py_DECREF(f);
            clearLogBuffer();
        });
    }

    void SetBoolean(const fmi2ValueReference* vr, std::size_t nvr, const fmi2Boolean* values) override
    {
        py_safe_run([this, &vr, nvr, &values](PyGILState_STATE gilState) {
            PyObject* vrs = PyList_New(nvr);
            PyObject* refs = PyList_New(nvr);
            for (int i = 0; i < nvr; i++) {
                PyList_SetItem(vrs, i, Py_BuildValue("i", vr[i]));
                PyList_SetItem(refs, i, PyBool_FromLong(values[i]));
            }

            auto f = PyObject_CallMethod(pInstance_, "set_boolean", "(OO)", vrs, refs);
            Py_DECREF(vrs);
            Py_DECREF(refs);
            if (f == nullptr) {
                handle_py_exception("[setBoolean] PyObject_CallMethod", gilState);
            }
            Py_DECREF(f);
            clearLogBuffer();
        });
    }

    void SetString(const fmi2ValueReference* vr, std::size_t nvr, fmi2String const* values) override
    {
        py_safe_run([this, &vr, nvr, &values](PyGILState_STATE gilState) {
            PyObject* vrs = PyList_New(nvr);
            PyObject* refs = PyList_New(nvr);
            for (int i = 0; i < nvr; i++) {
                PyList_SetItem(vrs, i, Py_BuildValue("i", vr[i]));
                PyList_SetItem(refs, i, Py_BuildValue("s", values[i]));
            }

            auto f = PyObject_CallMethod(pInstance_, "set_string", "(OO)", vrs, refs);
            Py_DECREF(vrs);
            Py_DECREF(refs);
            if (f == nullptr) {
                handle_py_exception("[setString] PyObject_CallMethod", gilState);
            }
            Py_DECREF(f);
            clearLogBuffer();
        });
    }

    void GetReal(const fmi2ValueReference* vr, std::size_t nvr, fmi2Real* values) const override
    {
        py_safe_run([this, &vr, nvr, &values](PyGILState_STATE gilState) {
            // flexrobot: as SetReal; and the answer is checked to be a list of nvr floats (upstream read
            // past a short list and handed PyFloat_AsDouble a null pointer)
            PyObject* vrs = valueReferences(vr, nvr);
            PyObject* refs = vrs != nullptr ? PyObject_CallMethodObjArgs(pInstance_, names_.get_real, vrs, nullptr) : nullptr;
            Py_XDECREF(vrs);
            if (refs != nullptr && !(PyList_Check(refs) && PyList_Size(refs) == static_cast<Py_ssize_t>(nvr))) {
                Py_CLEAR(refs);
                PyErr_Format(PyExc_TypeError, "get_real returned no list of %zu values", nvr);
            }
            if (refs == nullptr) {
                handle_py_exception("[getReal] PyObject_CallMethod", gilState);
            }

            for (std::size_t i = 0; i < nvr; i++) {
                values[i] = PyFloat_AsDouble(PyList_GetItem(refs, i));
            }
            Py_DECREF(refs);
            if (PyErr_Occurred()) {
                handle_py_exception("[getReal] PyFloat_AsDouble", gilState);
            }
            clearLogBuffer();
        });
    }

    void GetInteger(const fmi2ValueReference* vr, std::size_t nvr, fmi2Integer* values) const override
    {
        py_safe_run([this, &vr, nvr, &values](PyGILState_STATE gilState) {
            PyObject* vrs = PyList_New(nvr);
            for (int i = 0; i < nvr; i++) {
                PyList_SetItem(vrs, i, Py_BuildValue("i", vr[i]));
            }
            auto refs = PyObject_CallMethod(pInstance_, "get_integer", "O", vrs);
            Py_DECREF(vrs);
            if (refs == nullptr) {
                handle_py_exception("[getInteger] PyObject_CallMethod", gilState);
            }

            for (int i = 0; i < nvr; i++) {
                PyObject* value = PyList_GetItem(refs, i);
                values[i] = static_cast<fmi2Integer>(PyLong_AsLong(value));
            }
            Py_DECREF(refs);
            clearLogBuffer();
        });
    }

    void GetBoolean(const fmi2ValueReference* vr, std::size_t nvr, fmi2Boolean* values) const override
    {
        py_safe_run([this, &vr, nvr, &values](PyGILState_STATE gilState) {
            PyObject* vrs = PyList_New(nvr);
            for (int i = 0; i < nvr; i++) {
                PyList_SetItem(vrs, i, Py_BuildValue("i", vr[i]));
            }
            auto refs = PyObject_CallMethod(pInstance_, "get_boolean", "O", vrs);
            Py_DECREF(vrs);
            if (refs == nullptr) {
                handle_py_exception("[getBoolean] PyObject_CallMethod", gilState);
            }

            for (int i = 0; i < nvr; i++) {
                PyObject* value = PyList_GetItem(refs, i);
                values[i] = PyObject_IsTrue(value);
            }
            Py_DECREF(refs);
            clearLogBuffer();
        });
    }

    void GetString(const fmi2ValueReference* vr, std::size_t nvr, fmi2String* values) const override
    {
        py_safe_run([this, &vr, nvr, &values](PyGILState_STATE gilState) {
            clearStrBuffer();
            PyObject* vrs = PyList_New(nvr);
            for (int i = 0; i < nvr; i++) {
                PyList_SetItem(vrs, i, Py_BuildValue("i", vr[i]));
            }
            auto refs = PyObject_CallMethod(pInstance_, "get_string", "O", vrs);
            Py_DECREF(vrs);
            if (refs == nullptr) {
                handle_py_exception("[getString] PyObject_CallMethod", gilState);
            }

            for (int i = 0; i < nvr; i++) {
                PyObject* value = PyUnicode_AsEncodedString(PyList_GetItem(refs, i), "utf-8", nullptr);
                values[i] = PyBytes_AsString(value);
                strBuffer.emplace_back(value);
            }
            Py_DECREF(refs);
            clearLogBuffer();
        });
    }

    void GetFMUstate(fmi2FMUstate& state) override
    {
        py_safe_run([this, &state](PyGILState_STATE gilState) {
            auto f = PyObject_CallMethod(pInstance_, "_get_fmu_state", nullptr);
            if (f == nullptr) {
                handle_py_exception("[_get_fmu_state] PyObject_CallMethod", gilState);
            }
            state = reinterpret_cast<fmi2FMUstate*>(f);
            clearLogBuffer();
        });
    }

    void SetFMUstate(const fmi2FMUstate& state) override
    {
        py_safe_run([this, &state](PyGILState_STATE gilState) {
            auto pyState = reinterpret_cast<PyObject*>(state);
            auto f = PyObject_CallMethod(pInstance_, "_set_fmu_state", "(O)", pyState);
            if (f == nullptr) {
                handle_py_exception("[_set_fmu_state] PyObject_CallMethod", gilState);
            }
            Py_DECREF(f);        // flexrobot: upstream leaked the result (None) of every fmi2SetFMUstate
            clearLogBuffer();
        });
    }

    void FreeFMUstate(fmi2FMUstate& state) override
    {
        py_safe_run([this, &state](PyGILState_STATE gilState) {
            auto f = reinterpret_cast<PyObject*>(state);
            Py_XDECREF(f);
        });
    }

    size_t SerializedFMUstateSize(const fmi2FMUstate& state) override
    {
        size_t size;
        py_safe_run([this, &state, &size](PyGILState_STATE gilState) {
            auto pyState = reinterpret_cast<PyObject*>(state);
            PyObject* pyStateBytes = PyObject_CallMethod(pClass_, "_fmu_state_to_bytes", "(O)", pyState);
            if (pyStateBytes == nullptr) {
                handle_py_exception("[SerializedFMUstateSize] PyObject_CallMethod", gilState);
            }
            size = PyBytes_Size(pyStateBytes);
            Py_DECREF(pyStateBytes);
            clearLogBuffer();
        });
        return size;
    }

    void SerializeFMUstate(const fmi2FMUstate& state, fmi2Byte* bytes, size_t size) override
    {
        py_safe_run([this, &state, &bytes, size](PyGILState_STATE gilState) {
            auto pyState = reinterpret_cast<PyObject*>(state);
            PyObject* pyStateBytes = PyObject_CallMethod(pClass_, "_fmu_state_to_bytes", "(O)", pyState);
            if (pyStateBytes == nullptr) {
                handle_py_exception("[SerializeFMUstate] PyObject_CallMethod", gilState);
            }
            char* c = PyBytes_AsString(pyStateBytes);
            if (c == nullptr) {
                handle_py_exception("[SerializeFMUstate] PyBytes_AsString", gilState);
            }
            for (int i = 0; i < size; i++) {
                bytes[i] = c[i];
            }
            Py_DECREF(pyStateBytes);
            clearLogBuffer();
        });
    }

    void DeSerializeFMUstate(const fmi2Byte bytes[], size_t size, fmi2FMUstate& state) override
    {
        py_safe_run([this, &bytes, size, &state](PyGILState_STATE gilState) {
            PyObject* pyStateBytes = PyBytes_FromStringAndSize(bytes, size);
            if (pyStateBytes == nullptr) {
                handle_py_exception("[DeSerializeFMUstate] PyBytes_FromStringAndSize", gilState);
            }
            PyObject* pyState = PyObject_CallMethod(pClass_, "_fmu_state_from_bytes", "(O)", pyStateBytes);
            if (pyState == nullptr) {
                handle_py_exception("[DeSerializeFMUstate] PyObject_CallMethod", gilState);
            }
            state = reinterpret_cast<fmi2FMUstate*>(pyState);
            Py_DECREF(pyStateBytes);
            clearLogBuffer();
        });
    }

    ~PySlaveInstance() override
    {
        py_safe_run([this](PyGILState_STATE) {
            cleanPyObject();
        });
    }

private:
    fmu_data data_;

    // flexrobot: mutable, so that cleanPyObject (const) can null them after releasing them
    mutable PyObject* pClass_{};
    mutable PyObject* pInstance_{};
    mutable PyObject* pMessages_{};

    // flexrobot: the names the per-step calls use, interned once per instance (GIL held)
    struct Names
    {
        PyObject* do_step{};
        PyObject* set_real{};
        PyObject* get_real{};
        PyObject* msg{};
        PyObject* category{};
        PyObject* status{};

        void make()
        {
            if (do_step == nullptr) do_step = PyUnicode_InternFromString("do_step");
            if (set_real == nullptr) set_real = PyUnicode_InternFromString("set_real");
            if (get_real == nullptr) get_real = PyUnicode_InternFromString("get_real");
            if (msg == nullptr) msg = PyUnicode_InternFromString("msg");
            if (category == nullptr) category = PyUnicode_InternFromString("category");
            if (status == nullptr) status = PyUnicode_InternFromString("status");
        }
        bool ok() const
        {
            return do_step && set_real && get_real && msg && category && status;
        }
        void clear()
        {
            Py_CLEAR(do_step);
            Py_CLEAR(set_real);
            Py_CLEAR(get_real);
            Py_CLEAR(msg);
            Py_CLEAR(category);
            Py_CLEAR(status);
        }
    };
    mutable Names names_;

    // a new list of the value references as Python ints, or null with the Python error set
    static PyObject* valueReferences(const fmi2ValueReference* vr, std::size_t nvr)
    {
        PyObject* vrs = PyList_New(nvr);
        for (std::size_t i = 0; vrs != nullptr && i < nvr; i++) {
            PyObject* v = PyLong_FromUnsignedLong(vr[i]);
            if (v == nullptr || PyList_SetItem(vrs, i, v) != 0) {
                Py_CLEAR(vrs);
            }
        }
        return vrs;
    }

    mutable std::vector<PyObject*> strBuffer;
    mutable std::vector<PyObject*> logStrBuffer;

    std::string resourceLocation() const
    {
        return data_.resourceLocation;
    }

    void log(fmi2Status s, const std::string& message) const
    {
        data_.fmiLogger->log(s, message);
    }

    void log(fmi2Status s, const std::string& category, const std::string& message) const
    {
        data_.fmiLogger->log(s, category, message);
    }

    void clearStrBuffer() const
    {
        if (!strBuffer.empty()) {
            for (auto obj : strBuffer) {
                Py_DECREF(obj);
            }
            strBuffer.clear();
        }
    }

    void clearLogStrBuffer() const
    {
        if (!logStrBuffer.empty()) {
            for (auto obj : logStrBuffer) {
                Py_DECREF(obj);
            }
            logStrBuffer.clear();
        }
    }

    void cleanPyObject() const
    {
        clearLogBuffer();
        clearLogStrBuffer();
        clearStrBuffer();
        // flexrobot: release each object once. handle_py_exception releases them and the destructor
        // calls this again: upstream released them a second time (a double free of the instance,
        // its class and its log queue after any fmi2Fatal, then heap corruption at exit)
        Py_XDECREF(pClass_);
        pClass_ = nullptr;
        Py_XDECREF(pInstance_);
        pInstance_ = nullptr;
        Py_XDECREF(pMessages_);
        pMessages_ = nullptr;
        names_.clear();
    }


    void handle_py_exception(const std::string& what, PyGILState_STATE gilState) const
    {
        // flexrobot: fetch the error before anything else calls into Python (upstream released the
        // objects first, running Python code with the exception still set), release the objects
        // once (cleanPyObject nulls them), and always throw: every caller goes on to use the
        // result it found null (upstream returned silently when no exception was set)
        PyObject *pExcType = nullptr, *pExcValue = nullptr, *pExcTraceback = nullptr;
        PyErr_Fetch(&pExcType, &pExcValue, &pExcTraceback);

        std::ostringstream oss;
        oss << "Fatal py exception encountered: ";
        oss << what << "\n";
        if (pExcValue != nullptr) {
            PyObject* pRepr = PyObject_Repr(pExcValue);
            PyObject* pyStr = pRepr != nullptr ? PyUnicode_AsEncodedString(pRepr, "utf-8", nullptr) : nullptr;
            const char* text = pyStr != nullptr ? PyBytes_AsString(pyStr) : nullptr;
            oss << (text != nullptr ? text : "(the exception has no printable repr)");
            Py_XDECREF(pyStr);
            Py_XDECREF(pRepr);
        } else {
            oss << "unknown error";
        }

        PyErr_Clear();

        Py_XDECREF(pExcType);
        Py_XDECREF(pExcValue);
        Py_XDECREF(pExcTraceback);

        cleanPyObject();
        PyErr_Clear();

        PyGILState_Release(gilState);

        throw fatal_error(oss.str());
    }
};

namespace
{

std::mutex pyStateMutex{};
// flexrobot: the shared_ptr lives on the heap and is never destroyed by static destruction.
// Upstream made it a global object: at exit its destructor ran (an atexit handler) and released
// the PyState, then this library's __attribute__((destructor)) onLibraryUnload() assigned nullptr
// to the destroyed shared_ptr and released the freed control block a second time (valgrind:
// "Invalid read ... in finalizePythonInterpreter", block freed in __run_exit_handlers). In a
// process that exits with FMU libraries still loaded (C++ libraries are often not unloadable),
// that corrupted the heap in this build (g++ 12, -O2): glibc "corrupted double-linked list",
// SIGABRT, in 7 to 15 of 30 runs of a three-FMU scene in fmpy.ssp; 0 in 60 with this change.
// pythonfmu's own 0.7.0 binary, built elsewhere, showed no abort in 30 such runs.
std::shared_ptr<PyState>& pyStateRef()
{
    static auto* state = new std::shared_ptr<PyState>();
    return *state;
}

// flexrobot: the PyState is never ended here (see finalizePythonInterpreter below).
} // namespace

std::unique_ptr<SlaveInstance> pythonfmu::createInstance(fmu_data data)
{
    {
        auto const ensurePyStateAlive = [&]() {
            auto const lock = std::lock_guard{pyStateMutex};
            if (nullptr == pyStateRef()) pyStateRef() = std::make_shared<PyState>();
        };

        ensurePyStateAlive();
        auto c = std::make_unique<PySlaveInstance>(data);
        data.pyState = pyStateRef();
        return c;
    }
}


extern "C" {

// The PyState instance owns it's own thread for constructing and destroying the Py* from the same thread.
// Creation of an std::thread increments ref counter of a shared library. So, when the client unloads the library
// the library won't be freed, as std::thread is alive, and the std::thread itself waits for de-initialization request.
// Thus, use DllMain on Windows and __attribute__((destructor)) on Linux for signaling to the PyState about de-initialization.
void finalizePythonInterpreter()
{
    // flexrobot: the PyState lives until the process ends. FMUs built by flexrobot load this library
    // through their loader (fmus/fmi/export/loader), which never unloads it, so this runs only at
    // process exit. Ending the PyState there (upstream) runs Py_Finalize, in a host without Python,
    // from a library destructor after other libraries' teardown: the ecos CLI and a plain C host
    // segfaulted at exit in 3 to 7 of 20 runs, whether the PyState ended in an exit handler or in
    // this destructor. In a Python host the PyState's thread has long exited and nothing is lost;
    // in a host without Python the interpreter is simply not finalized at exit.
}
}

namespace
{

#ifdef _WIN32
#    include <windows.h>

BOOL APIENTRY DllMain(HMODULE hModule,
    DWORD ul_reason_for_call,
    LPVOID lpReserved)
{
    switch (ul_reason_for_call) {
        case DLL_PROCESS_ATTACH:
            break;
        case DLL_THREAD_ATTACH:
        case DLL_THREAD_DETACH:
            break;
        case DLL_PROCESS_DETACH:
            finalizePythonInterpreter();
            break;
    }
    return TRUE;
}
#elif defined(__linux__)
__attribute__((destructor)) void onLibraryUnload()
{
    finalizePythonInterpreter();
}
#else
#    error port the code
#endif
} // namespace
